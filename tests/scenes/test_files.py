"""scenes.files: the one atomic write and the one EXR reader/writer (scenes, harness)."""
import os
import stat
import threading

import numpy as np
import pytest

from scenes import files

RNG_SEED = 1234


# --- atomic_write ------------------------------------------------------------------


def test_atomic_write_bytes_text_and_writer(tmp_path):
    assert files.atomic_write(tmp_path / "a.bin", b"\x00\x01") == tmp_path / "a.bin"
    files.atomic_write(tmp_path / "b.txt", "ünïcode\n")
    files.atomic_write(tmp_path / "c.npz", lambda tmp: np.savez(tmp, x=np.arange(3)))  # savez keeps a .npz name
    assert (tmp_path / "a.bin").read_bytes() == b"\x00\x01"
    assert (tmp_path / "b.txt").read_text(encoding="utf-8") == "ünïcode\n"
    with np.load(tmp_path / "c.npz") as z:
        assert z["x"].tolist() == [0, 1, 2]
    assert sorted(os.listdir(tmp_path)) == ["a.bin", "b.txt", "c.npz"]  # no temp file left behind


def test_atomic_write_replaces_an_existing_file(tmp_path):
    target = tmp_path / "x.json"
    target.write_text("old")
    files.atomic_write(target, "new")
    assert target.read_text() == "new"


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002], ids=oct)
def test_atomic_write_gives_the_mode_of_an_ordinary_new_file(tmp_path, umask):
    """mkstemp makes its file 0o600; the target gets 0o666 less the umask, like open()."""
    old = os.umask(umask)
    try:
        files.atomic_write(tmp_path / "a.txt", "x")
        assert files.default_file_mode() == 0o666 & ~umask
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o666 & ~umask


def test_failed_write_removes_the_temp_file_and_keeps_the_old_one(tmp_path):
    target = tmp_path / "a.png"
    target.write_bytes(b"old")

    def explode(tmp):
        with open(tmp, "wb") as f:
            f.write(b"half")
        raise RuntimeError("encoder failed")

    with pytest.raises(RuntimeError, match="encoder failed"):
        files.atomic_write(target, explode)
    assert target.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["a.png"]


def test_a_missing_folder_is_an_error_not_a_temp_file_elsewhere(tmp_path):
    with pytest.raises(FileNotFoundError):
        files.atomic_write(tmp_path / "no" / "a.txt", "x")
    assert os.listdir(tmp_path) == []


def test_concurrent_writers_of_one_file_do_not_collide(tmp_path):
    """Unique temporary names: every writer's rename succeeds and the file holds one
    writer's whole content (fixed temp names made writers clobber each other's temp)."""
    target = tmp_path / "results.json"
    contents = [str(i) * 20000 for i in range(8)]
    errors = []

    def write(text):
        try:
            for _ in range(20):
                files.atomic_write(target, text)
        except Exception as exc:  # pragma: no cover - the failure being tested for
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(c,)) for c in contents]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert target.read_text() in contents
    assert os.listdir(tmp_path) == ["results.json"]


# --- EXR -----------------------------------------------------------------------------


def test_exr_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(RNG_SEED)
    img = (rng.uniform(0, 1, size=(17, 31, 3)) * 10.0 ** rng.integers(-6, 6, size=(17, 31, 3))).astype(np.float32)
    img[0, 0] = [0.0, 1e-30, 65504.0 * 4]  # denormal-ish and above half's range: float32 kept
    path = tmp_path / "x.exr"
    files.write_exr(path, img)
    back = files.read_exr(path)
    assert back.dtype == np.float32 and back.shape == img.shape
    assert np.array_equal(back, img)
    assert os.listdir(tmp_path) == ["x.exr"]  # no temp file left behind


def test_exr_grey_round_trip_and_as_rgb(tmp_path):
    """(H, W) arrays are channel Y (the cache's variance maps); `rgb` repeats it."""
    grey = np.random.default_rng(RNG_SEED).uniform(size=(5, 7)).astype(np.float32)
    files.write_exr(tmp_path / "y.exr", grey)
    assert np.array_equal(files.read_exr(tmp_path / "y.exr"), grey)
    assert np.array_equal(files.read_exr(tmp_path / "y.exr", rgb=True), np.repeat(grey[..., None], 3, axis=-1))


def test_exr_writes_strided_views_correctly(tmp_path):
    rng = np.random.default_rng(RNG_SEED)
    big = rng.uniform(size=(8, 20, 4)).astype(np.float32)
    view = big[:, ::2, :3]
    assert not view.flags.c_contiguous
    files.write_exr(tmp_path / "v.exr", view)
    assert np.array_equal(files.read_exr(tmp_path / "v.exr"), view)


@pytest.mark.parametrize("umask", [0o022, 0o077], ids=oct)
def test_exr_follows_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        files.write_exr(tmp_path / "a.exr", np.zeros((2, 2, 3), np.float32))
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.exr").stat().st_mode) == 0o666 & ~umask


def test_exr_reads_separate_half_channels_and_rgba(tmp_path):
    import OpenEXR

    rng = np.random.default_rng(RNG_SEED)
    r, g, b = (rng.uniform(size=(5, 6)).astype(np.float16) for _ in range(3))
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {"R": r, "G": g, "B": b}).write(str(tmp_path / "h.exr"))
    img = files.read_exr(tmp_path / "h.exr")
    assert img.dtype == np.float32
    assert np.array_equal(img, np.stack([r, g, b], axis=-1).astype(np.float32))
    rgba = rng.uniform(size=(3, 4, 4)).astype(np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}  # File() fills it in
    OpenEXR.File(header, {"RGBA": rgba}).write(str(tmp_path / "a.exr"))
    assert np.array_equal(files.read_exr(tmp_path / "a.exr"), rgba[..., :3])


def test_exr_errors(tmp_path):
    with pytest.raises(OSError, match="no such EXR file"):
        files.read_exr(tmp_path / "missing.exr")
    (tmp_path / "junk.exr").write_bytes(b"not an exr at all" * 4)
    with pytest.raises(OSError, match="cannot read EXR"):
        files.read_exr(tmp_path / "junk.exr")
    with pytest.raises(ValueError, match=r"\(H, W, 3\) or \(H, W\)"):
        files.write_exr(tmp_path / "bad.exr", np.zeros((4, 4, 2)))
    assert not (tmp_path / "bad.exr").exists()
    assert sorted(os.listdir(tmp_path)) == ["junk.exr"]


def test_the_mode_is_read_without_touching_the_umask(tmp_path, monkeypatch):
    """Where /proc/self/status tells the umask (Linux), reading it does not set it: a
    set-and-restore would race with other threads' writes."""
    if not os.path.exists("/proc/self/status"):
        pytest.skip("no /proc/self/status")
    old = os.umask(0o027)
    try:
        def no_umask(_):
            raise AssertionError("os.umask called")

        monkeypatch.setattr(files.os, "umask", no_umask)
        assert files.default_file_mode() == 0o640
        files.atomic_write(tmp_path / "a.txt", "x")
        monkeypatch.undo()
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o640
