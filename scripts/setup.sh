#!/usr/bin/env bash
# Set up penumbra: a virtual environment in .venv with the project, its test tools and
# the llvmpipe peer (moderngl), and (where this runs as root with apt) Debian's libLLVM 19
# for Mitsuba's llvm_ad_rgb and Mesa's EGL + llvmpipe for `penumbra bench --peer`.
# Idempotent: a second run only re-installs when pyproject.toml changed.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=.venv
STAMP=$VENV/.installed

say() { printf 'setup: %s\n' "$*"; }
as_root_apt() { [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; }
apt_install() {
  # apt-get update once per run, then install quietly.
  if [ -z "${APT_UPDATED:-}" ]; then apt-get update -qq >/dev/null; APT_UPDATED=1; fi
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null 2>&1
}

# 1. A Python >= 3.11.
PY=""
for cand in python3.11 python3.12 python3.13 python3; do
  if command -v "$cand" >/dev/null 2>&1 && "$cand" -c 'import sys; sys.exit(sys.version_info < (3, 11))'; then
    PY=$cand; break
  fi
done
if [ -z "$PY" ]; then
  if as_root_apt; then say "installing python3 (Debian)"; apt_install python3 python3-venv; PY=python3
  else echo "setup: error: need Python >= 3.11 (none found on PATH)" >&2; exit 2; fi
fi

# 2. The virtual environment (Debian splits venv/ensurepip into python3-venv).
if [ ! -x "$VENV/bin/python" ]; then
  if ! "$PY" -m venv "$VENV" >/dev/null 2>&1; then
    rm -rf "$VENV"
    if as_root_apt; then
      ver=$("$PY" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')
      say "installing python$ver-venv (Debian)"; apt_install "python$ver-venv" || apt_install python3-venv
      "$PY" -m venv "$VENV"
    else
      echo "setup: error: '$PY -m venv' failed; install your distribution's python3-venv" >&2; exit 2
    fi
  fi
  say "created $VENV with $("$VENV/bin/python" --version)"
fi

# 3. The project (editable), its test tools and the llvmpipe peer's moderngl.
if [ ! -f "$STAMP" ] || [ pyproject.toml -nt "$STAMP" ]; then
  say "installing penumbra and its dependencies into $VENV"
  log=$VENV/pip.log
  if ! { "$VENV/bin/python" -m pip install -q --disable-pip-version-check --upgrade pip &&
         "$VENV/bin/python" -m pip install -q --disable-pip-version-check -e '.[test,peer]'; } >"$log" 2>&1; then
    tail -n 30 "$log" >&2
    echo "setup: error: pip install failed (full log: $log)" >&2
    exit 1
  fi
  touch "$STAMP"
fi

# 4. libLLVM >= 17 for Mitsuba's llvm_ad_rgb variant (Debian's default LLVM 15 aborts it).
have_llvm() {
  for f in /usr/lib/llvm-{17,18,19,20,21}/lib/libLLVM*.so* /usr/lib/x86_64-linux-gnu/libLLVM-{17,18,19,20,21}*.so* /usr/lib/x86_64-linux-gnu/libLLVM.so.{17,18,19,20,21}*; do
    [ -e "$f" ] && { echo "$f"; return 0; }
  done
  return 1
}
if lib=$(have_llvm); then
  say "libLLVM for llvm_ad_rgb: $lib"
elif as_root_apt; then
  apt-get update -qq >/dev/null 2>&1 && APT_UPDATED=1 || true
  candidate=$(apt-cache policy libllvm19 2>/dev/null | sed -n 's/^ *Candidate: *//p')
  if [ -n "$candidate" ] && [ "$candidate" != "(none)" ] && apt_install libllvm19; then
    say "installed Debian's libllvm19 for Mitsuba's llvm_ad_rgb: $(have_llvm || echo 'library not found after install')"
  else
    say "could not install libllvm19 with apt; Mitsuba will fall back to scalar_rgb"
  fi
else
  say "no libLLVM >= 17 and not root with apt; Mitsuba will fall back to scalar_rgb"
fi

# 5. A headless browser for the report test (tests/reports/test_browser.py skips, saying
#    so, without one). Debian's chromium; skipped with PENUMBRA_NO_BROWSER=1.
have_browser() { command -v chromium || command -v chromium-browser || command -v google-chrome; }
if [ -n "${PENUMBRA_NO_BROWSER:-}" ]; then
  say "PENUMBRA_NO_BROWSER set: not installing a browser (the report's browser test will skip)"
elif b=$(have_browser); then
  say "headless browser for the report test: $b"
elif as_root_apt; then
  [ -n "${APT_UPDATED:-}" ] || { apt-get update -qq >/dev/null 2>&1 && APT_UPDATED=1 || true; }
  if apt_install chromium; then
    say "installed Debian's chromium for the report's browser test: $(have_browser)"
  else
    say "could not install chromium with apt; the report's browser test will skip"
  fi
else
  say "no chromium and not root with apt; the report's browser test will skip"
fi

# 6. Mesa's EGL and llvmpipe for `penumbra bench raster|techniques --peer` (moderngl's
#    standalone EGL context; tests/harness/test_peer.py skips, saying so, without them).
have_egl_mesa() {
  # glvnd's libEGL (libegl1), Mesa's EGL vendor (libegl-mesa0) and llvmpipe (libgl1-mesa-dri)
  local egl="" mesa="" dri=""
  for f in /usr/lib/*/libEGL.so.1 /usr/lib64/libEGL.so.1; do [ -e "$f" ] && egl=$f; done
  for f in /usr/lib/*/libEGL_mesa.so.0 /usr/lib64/libEGL_mesa.so.0; do [ -e "$f" ] && mesa=$f; done
  for f in /usr/lib/*/dri/swrast_dri.so /usr/lib64/dri/swrast_dri.so; do [ -e "$f" ] && dri=$f; done
  [ -n "$egl" ] && [ -n "$mesa" ] && [ -n "$dri" ] && echo "$mesa, $dri"
}
if egl=$(have_egl_mesa); then
  say "Mesa EGL + llvmpipe for bench --peer: $egl"
elif as_root_apt; then
  [ -n "${APT_UPDATED:-}" ] || { apt-get update -qq >/dev/null 2>&1 && APT_UPDATED=1 || true; }
  if apt_install libegl1 libegl-mesa0 libgl1-mesa-dri; then
    say "installed Debian's libegl1 libegl-mesa0 libgl1-mesa-dri for bench --peer: $(have_egl_mesa || echo 'libEGL_mesa not found after install')"
  else
    say "could not install libegl1 libegl-mesa0 libgl1-mesa-dri with apt; bench --peer will say how to get them"
  fi
else
  say "no Mesa EGL/llvmpipe and not root with apt; bench --peer will say how to get them"
fi

# 7. The rasterizer's numba kernels compiled into their cache (rasterizer/__pycache__), in
#    one process per core (harness/prebuild.py): a fresh checkout's first run or test
#    session otherwise compiles them one after another. Seconds when they are cached;
#    skipped with PENUMBRA_NO_PREBUILD=1. Nothing depends on it: a kernel not compiled
#    here compiles on first use.
if [ -n "${PENUMBRA_NO_PREBUILD:-}" ]; then
  say "PENUMBRA_NO_PREBUILD set: the numba kernels compile on first use"
elif ! out=$("$VENV/bin/python" -m harness.prebuild 2>&1); then
  printf '%s\n' "$out" | tail -n 20 >&2
  say "prebuild failed (above); the numba kernels compile on first use"
else
  say "${out##*$'\n'}"
fi
