"""Mitsuba variant choice: libLLVM discovery, subprocess probes, overrides, activation."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from harness.variant import (VariantChoice, available_variants, choose_variant, doctor_info,
                             explicit_llvm, find_llvm, has_nvidia, is_libllvm, llvm_version,
                             probe)

REPO = Path(__file__).resolve().parents[2]
LLVM15 = "/usr/lib/x86_64-linux-gnu/libLLVM-15.so.1"
LLVM19 = "/usr/lib/x86_64-linux-gnu/libLLVM-19.so"
needs_llvm15 = pytest.mark.skipif(not os.path.exists(LLVM15), reason="no Debian LLVM 15")
needs_llvm19 = pytest.mark.skipif(not os.path.exists(LLVM19), reason="no Debian LLVM 19")


def clean_environ(**extra: str) -> dict[str, str]:
    """This process's environment without the variables the choice depends on."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("DRJIT_LIBLLVM_PATH", "PENUMBRA_VARIANT")}
    return {**env, **extra}


def run_python(code: str, **extra: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter that can import the repository's packages."""
    env = clean_environ(PYTHONPATH=str(REPO), **extra)
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=120)


@pytest.mark.parametrize("path, version", [
    ("libLLVM-19.so", 19),
    ("libLLVM.so.19.1", 19),
    ("libLLVM.so.18.1", 18),
    ("libLLVM-15.so.1", 15),
    ("libLLVM-14.0.6.so.1", 14),
    ("libLLVM-17git.so", 17),
    ("libLLVM-20.1.8-rust-1.90.so", 20),
    ("/usr/lib/llvm-19/lib/libLLVM.so", 19),
    ("/usr/lib64/llvm17/lib/libLLVM.so", 17),
    ("/opt/somewhere/libLLVM.so", None),
])
def test_llvm_version_from_file_names(path, version):
    assert llvm_version(path) == version


def test_llvm_version_follows_a_symlink_without_a_version(tmp_path):
    (tmp_path / "libLLVM.so.19.1").write_bytes(b"")
    (tmp_path / "libLLVM.so").symlink_to("libLLVM.so.19.1")
    assert llvm_version(tmp_path / "libLLVM.so") == 19


@pytest.mark.parametrize("name, expected", [
    ("libLLVM-19.so", True), ("libLLVM.so.18.1", True), ("libLLVM.so", True),
    ("libLLVMX86Desc.so", False), ("libLLVM-C.so", False), ("libLLVM-19.a", False),
])
def test_only_the_monolithic_library_counts(name, expected):
    assert is_libllvm(name) is expected


@pytest.fixture
def fake_tree(tmp_path):
    """A multiarch dir with LLVM 15, 18 and 19 (19 as symlink + file) and an llvm-20 dir."""
    gnu = tmp_path / "x86_64-linux-gnu"
    gnu.mkdir()
    for name in ("libLLVM-15.so.1", "libLLVM.so.19.1", "libLLVM.so.18.1", "libLLVMX86Desc.so"):
        (gnu / name).write_bytes(b"")
    (gnu / "libLLVM-15.so").symlink_to("libLLVM-15.so.1")
    (gnu / "libLLVM-19.so").symlink_to("libLLVM.so.19.1")
    llvm20 = tmp_path / "llvm-20" / "lib"
    llvm20.mkdir(parents=True)
    (llvm20 / "libLLVM.so").write_bytes(b"")
    return gnu, llvm20


def test_find_llvm_lists_17_and_newer_newest_first_once_each(fake_tree):
    gnu, llvm20 = fake_tree
    found = find_llvm({}, roots=[gnu, llvm20])
    assert found == [str(llvm20 / "libLLVM.so"), str(gnu / "libLLVM-19.so"),
                     str(gnu / "libLLVM.so.18.1")]


def test_explicit_libllvm_path_comes_first(fake_tree):
    gnu, llvm20 = fake_tree
    explicit = str(gnu / "libLLVM.so.18.1")
    found = find_llvm({"DRJIT_LIBLLVM_PATH": explicit}, roots=[gnu, llvm20])
    assert found == [explicit, str(llvm20 / "libLLVM.so"), str(gnu / "libLLVM-19.so")]


def test_explicit_old_or_missing_libllvm_is_ignored_with_a_note(fake_tree, tmp_path):
    gnu, _ = fake_tree
    old = {"DRJIT_LIBLLVM_PATH": str(gnu / "libLLVM-15.so.1")}
    assert str(gnu / "libLLVM-15.so.1") not in find_llvm(old, roots=[gnu])
    path, note = explicit_llvm(old)
    assert path is None and "LLVM 15 (< 17)" in note
    path, note = explicit_llvm({"DRJIT_LIBLLVM_PATH": str(tmp_path / "nope.so")})
    assert path is None and "does not exist" in note


def test_available_variants_match_mitsuba():
    done = run_python("import mitsuba; print(','.join(mitsuba.variants()))")
    assert done.returncode == 0, done.stderr
    assert available_variants() == tuple(done.stdout.strip().split(","))


def test_valid_override_is_chosen_without_probing():
    choice = choose_variant(clean_environ(PENUMBRA_VARIANT="scalar_rgb"))
    assert choice.variant == "scalar_rgb" and choice.llvm_path is None
    assert "PENUMBRA_VARIANT" in choice.reason


def test_llvm_override_takes_the_newest_libllvm(fake_tree):
    gnu, llvm20 = fake_tree
    choice = choose_variant(clean_environ(PENUMBRA_VARIANT="llvm_ad_rgb"),
                            llvm_roots=[gnu, llvm20])
    assert choice.llvm_path == str(llvm20 / "libLLVM.so")
    assert "PENUMBRA_VARIANT" in choice.reason and "libLLVM 20" in choice.reason


def test_unknown_override_is_a_one_line_value_error():
    with pytest.raises(ValueError) as error:
        choose_variant(clean_environ(PENUMBRA_VARIANT="vulkan_rgb"))
    message = str(error.value)
    assert "\n" not in message and "vulkan_rgb" in message and "scalar_rgb" in message


def test_scalar_probe_passes():
    assert probe("scalar_rgb", None, environ=clean_environ()) == (True, "ok")


@needs_llvm15
def test_llvm15_probe_fails_without_killing_us():
    ok, reason = probe("llvm_ad_rgb", LLVM15, environ=clean_environ())
    assert not ok
    assert "SIGABRT" in reason and "\n" not in reason


def test_probe_timeout_is_reported():
    assert probe("scalar_rgb", None, timeout=0.01, environ=clean_environ()) == (
        False, "timed out after 0.01 s")


def test_no_libllvm_falls_back_to_scalar(tmp_path):
    if has_nvidia(os.environ):
        pytest.skip("a GPU machine would choose cuda_ad_rgb")
    choice = choose_variant(clean_environ(), llvm_roots=[tmp_path])
    assert choice == VariantChoice(
        "scalar_rgb", "scalar_rgb: no libLLVM ≥ 17 found (LLVM 15 aborts llvm_ad_rgb); "
                      "no NVIDIA GPU", None)


def test_broken_libllvm_fails_the_probe_and_falls_back_to_scalar(tmp_path):
    if has_nvidia(os.environ):
        pytest.skip("a GPU machine would choose cuda_ad_rgb")
    (tmp_path / "libLLVM-19.so").write_bytes(b"not a shared library")
    choice = choose_variant(clean_environ(), llvm_roots=[tmp_path])
    assert choice.variant == "scalar_rgb" and choice.llvm_path is None
    assert f"libLLVM 19 at {tmp_path / 'libLLVM-19.so'} failed the probe" in choice.reason
    assert "\n" not in choice.reason


@needs_llvm19
def test_this_machine_chooses_llvm_19():
    if has_nvidia(os.environ):
        pytest.skip("a GPU machine would choose cuda_ad_rgb")
    choice = choose_variant(clean_environ())
    assert choice.variant == "llvm_ad_rgb"
    assert llvm_version(choice.llvm_path) == 19
    assert choice.reason == (f"llvm_ad_rgb: libLLVM 19 at {choice.llvm_path} passed the "
                             "probe; no NVIDIA GPU")


@needs_llvm15
@needs_llvm19
def test_old_explicit_libllvm_is_ignored_and_said_so():
    if has_nvidia(os.environ):
        pytest.skip("a GPU machine would choose cuda_ad_rgb")
    choice = choose_variant(clean_environ(DRJIT_LIBLLVM_PATH=LLVM15))
    assert choice.variant == "llvm_ad_rgb" and llvm_version(choice.llvm_path) == 19
    assert f"DRJIT_LIBLLVM_PATH={LLVM15} is LLVM 15 (< 17), ignored" in choice.reason


def test_a_gpu_that_fails_its_probe_is_reported_and_skipped(tmp_path):
    if has_nvidia(os.environ):
        pytest.skip("there is a real NVIDIA driver here")
    fake = tmp_path / "nvidia-smi"
    fake.write_text("#!/bin/sh\nexit 0\n")
    fake.chmod(0o755)
    env = clean_environ(PATH=f"{tmp_path}{os.pathsep}{os.environ.get('PATH', '')}")
    choice = choose_variant(env, llvm_roots=[tmp_path])
    assert choice.variant == "scalar_rgb"
    assert "NVIDIA GPU present but cuda_ad_rgb failed the probe" in choice.reason


@needs_llvm15
@needs_llvm19
def test_activate_overrides_an_old_default_libllvm():
    done = run_python(
        "from harness.variant import activate, choose_variant\n"
        "mi = activate(choose_variant())\n"
        "import drjit as dr\n"
        "x = dr.maximum(mi.Float([1, 2, 3]), 2.0); dr.eval(x)\n"
        "print(mi.variant(), list(x))\n", DRJIT_LIBLLVM_PATH=LLVM15)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split()[0] in ("llvm_ad_rgb", "cuda_ad_rgb")
    assert "[2.0, 2.0, 3.0]" in done.stdout


@needs_llvm19
def test_activate_refuses_after_drjit_was_imported():
    done = run_python(
        "import drjit\n"
        "from harness.variant import VariantChoice, activate\n"
        f"activate(VariantChoice('llvm_ad_rgb', 'test', {LLVM19!r}))\n")
    assert done.returncode != 0 and "imported before activate" in done.stderr


def test_doctor_info_reports_versions_and_threads():
    info = doctor_info(VariantChoice("scalar_rgb", "because", None))
    assert set(info) == {"variant", "reason", "llvm_path", "mitsuba_version",
                         "drjit_version", "numba_threads"}
    assert info["variant"] == "scalar_rgb" and info["numba_threads"] >= 1
    assert info["mitsuba_version"][0].isdigit()
