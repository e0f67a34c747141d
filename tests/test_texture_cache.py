"""The on-disk texture cache (gvfrl.sim.worlds.cached_texture): bit-identical to a fresh
build, invalidated by the world file and the builder, corrupt entries rebuilt, concurrent
writers and readers in two processes."""

import os
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from gvfrl.sim import worlds
from gvfrl.sim.worlds import _load_world_cached, load_world, texture_cache_dir

ROAD = """\
name: mine
world: jackal
split: train
shape: polygon
control_points: [[0, 0], [3, 0], [3, 2], [0, 2]]
corner_radius: 0.3
lane_width: 0.76
surface: carpet_a
marking:
  brightness: {brightness}
"""


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A fresh cache folder and an empty in-memory cache; counts the texture builds."""
    monkeypatch.setenv("GVFRL_CACHE_DIR", str(tmp_path / "cache"))
    _load_world_cached.cache_clear()
    builds = []
    real = worlds.build_texture

    def counting_build(spec, road):
        builds.append(spec.name)
        return real(spec, road)

    monkeypatch.setattr(worlds, "build_texture", counting_build)
    yield tmp_path / "cache" / "textures", builds, real
    _load_world_cached.cache_clear()


def reload(*args, **kw):
    """load_world past the in-memory cache: from the disk cache or a build."""
    _load_world_cached.cache_clear()
    return load_world(*args, **kw)


def envs_with_road(tmp_path, brightness=235, extra=""):
    d = tmp_path / "envs"
    (d / "jackal").mkdir(parents=True, exist_ok=True)
    (d / "jackal" / "mine.yaml").write_text(ROAD.format(brightness=brightness) + extra)
    return d


def assert_same_texture(world, built):
    texture, gray, x0, y1, res = built
    assert world.gray.dtype == np.uint8 and np.array_equal(world.gray, gray)
    if texture is None:
        assert world.texture is None
    else:
        assert world.texture.dtype == np.uint8 and np.array_equal(world.texture, texture)
    assert (world.x0, world.y1, world.res) == (x0, y1, res)


@pytest.mark.parametrize("world, name", [("jackal", "circle"), ("torcs", "dirt-2")])
def test_cached_texture_is_bit_identical_to_a_fresh_build(cache, world, name):
    folder, builds, build = cache
    first = reload(world, name)
    assert builds == [name] and len(list(folder.glob("*.npz"))) == 1
    second = reload(world, name)
    assert builds == [name]  # read from disk, not rebuilt
    assert second is not first
    assert_same_texture(second, build(second.spec, second.road))


def test_a_changed_world_file_or_builder_invalidates(cache, tmp_path, monkeypatch):
    folder, builds, build = cache
    envs = envs_with_road(tmp_path, brightness=235)
    bright = reload("jackal", "mine", envs_dir=envs)
    (entry_bright,) = folder.glob("*.npz")
    envs_with_road(tmp_path, brightness=120)  # darker tape: another texture
    dark = reload("jackal", "mine", envs_dir=envs)
    assert len(builds) == 2
    assert not np.array_equal(dark.texture, bright.texture)
    assert_same_texture(dark, build(dark.spec, dark.road))
    (entry_dark,) = set(folder.glob("*.npz")) - {entry_bright}
    # both unused for two days; reading the dark one marks it used
    two_days_ago = time.time() - 2 * 86400
    for e in (entry_bright, entry_dark):
        os.utime(e, (two_days_ago, two_days_ago))
    assert_same_texture(reload("jackal", "mine", envs_dir=envs), build(dark.spec, dark.road))
    assert len(builds) == 2
    # a change of the file's bytes alone (a comment) is a new key too; writing its entry
    # removes the road's entry unused for two days and keeps the one just read
    envs_with_road(tmp_path, brightness=120, extra="# a comment\n")
    reload("jackal", "mine", envs_dir=envs)
    assert len(builds) == 3
    assert not entry_bright.exists() and entry_dark.exists()
    assert len(list(folder.glob("*.npz"))) == 2
    # a new builder version
    try:
        with monkeypatch.context() as m:
            m.setattr(worlds, "TEXTURE_BUILDER_VERSION", worlds.TEXTURE_BUILDER_VERSION + 1)
            worlds._builder_digest.cache_clear()
            reload("jackal", "mine", envs_dir=envs)
    finally:
        worlds._builder_digest.cache_clear()
    assert len(builds) == 4
    # a replaced surface is its own entry, next to the file's
    n_entries = len(list(folder.glob("*.npz")))
    reload("jackal", "mine", surface="carpet_b", envs_dir=envs)
    assert len(builds) == 5 and len(list(folder.glob("*@carpet_b-*.npz"))) == 1
    assert len(list(folder.glob("*.npz"))) == n_entries + 1


def _flip_middle_byte(p: Path):
    raw = bytearray(p.read_bytes())
    raw[len(raw) // 2] ^= 0x10
    p.write_bytes(bytes(raw))


@pytest.mark.parametrize("damage", [
    _flip_middle_byte,
    lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 3]),
    lambda p: p.write_bytes(b""),
], ids=["bit-flip", "truncated", "empty"])
def test_a_corrupt_entry_is_rebuilt(cache, tmp_path, damage):
    folder, builds, build = cache
    envs = envs_with_road(tmp_path)
    w = reload("jackal", "mine", envs_dir=envs)
    (entry,) = folder.glob("*.npz")
    damage(entry)
    with pytest.warns(RuntimeWarning, match="unreadable entry"):
        again = reload("jackal", "mine", envs_dir=envs)
    assert len(builds) == 2
    assert_same_texture(again, build(w.spec, w.road))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the rewritten entry reads cleanly
        assert_same_texture(reload("jackal", "mine", envs_dir=envs), build(w.spec, w.road))
    assert len(builds) == 2


def test_cache_off_or_unwritable(cache, tmp_path, monkeypatch):
    folder, builds, build = cache
    envs = envs_with_road(tmp_path)
    monkeypatch.setenv("GVFRL_CACHE_DIR", "off")
    assert texture_cache_dir() is None
    reload("jackal", "mine", envs_dir=envs)
    reload("jackal", "mine", envs_dir=envs)
    assert len(builds) == 2
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("GVFRL_CACHE_DIR", str(blocker))
    with pytest.warns(RuntimeWarning, match="cannot write"):
        w = reload("jackal", "mine", envs_dir=envs)
    assert_same_texture(w, build(w.spec, w.road))


_WORKER = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    import numpy as np
    from gvfrl.sim import worlds
    envs, me, rounds = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
    (envs / f"ready-{me}").touch()
    while len(list(envs.glob("ready-*"))) < 2:  # start together
        time.sleep(0.001)
    w = worlds.load_world("jackal", "mine", envs_dir=envs)  # both build and write at once
    key = worlds.texture_cache_key(w.spec, w.road)
    folder = worlds.texture_cache_dir()
    path = folder / f"{worlds._entry_stem(w.spec)}-{key}.npz"
    built = (w.texture, w.gray, w.x0, w.y1, w.res)
    for k in range(rounds):  # write and read while the other process does the same
        worlds._write_entry(folder, path, key, built)
        got = worlds._read_entry(path, key)
        assert got is not None, f"round {k}: a reader saw an incomplete entry"
        assert np.array_equal(got[1], w.gray) and np.array_equal(got[0], w.texture)
    print("ok")
""")


@pytest.mark.slow  # two Python start-ups: about 3 s on an idle machine
def test_two_processes_writing_at_once_leave_a_valid_entry(cache, tmp_path):
    folder, builds, build = cache
    envs = envs_with_road(tmp_path)
    script = tmp_path / "worker.py"
    script.write_text(_WORKER)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1]),
           "PYTHONWARNINGS": "error::RuntimeWarning", "OMP_NUM_THREADS": "1"}
    procs = [subprocess.Popen([sys.executable, str(script), str(envs), str(i), "15"], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for i in range(2)]
    deadline = time.monotonic() + 120
    for p in procs:
        out, err = p.communicate(timeout=max(deadline - time.monotonic(), 1))
        assert p.returncode == 0 and out.strip() == "ok", err[-2000:]
    names = sorted(p.name for p in folder.iterdir())
    assert len(names) == 1 and names[0].endswith(".npz"), names  # no temp files left
    w = reload("jackal", "mine", envs_dir=envs)
    assert builds == []  # the entry the processes left is read, and it is whole
    assert_same_texture(w, build(w.spec, w.road))
