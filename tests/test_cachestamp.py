"""The kernel cache stamp drops this package's numba cache files when a kernel file changes."""
import os

from rtcldl.kernels import _cachestamp


def _setup(tmp_path):
    src = tmp_path / "src"
    cache = tmp_path / "cache"
    src.mkdir()
    cache.mkdir()
    (src / "network.py").write_text("x = 1\n")
    (src / "learner.py").write_text("y = 2\n")
    return src, cache


def _fill(cache):
    names = ["network.network_forward-10.py311.nbi", "network.network_forward-10.py311.1.nbc",
             "learner.learner_tick-5.py311.nbi", "other.thing-1.py311.nbi"]
    for n in names:
        (cache / n).write_text("")
    return names


def test_first_run_drops_then_keeps(tmp_path):
    src, cache = _setup(tmp_path)
    _fill(cache)
    assert _cachestamp.refresh(src, cache) is True
    # only this package's modules are dropped; a foreign module's cache stays
    assert sorted(p.name for p in cache.iterdir()) == ["other.thing-1.py311.nbi",
                                                       "rtcldl-kernels.stamp"]
    _fill(cache)
    assert _cachestamp.refresh(src, cache) is False  # nothing changed: cache kept
    assert (cache / "learner.learner_tick-5.py311.nbi").exists()


def test_editing_any_kernel_file_drops_every_kernel_cache(tmp_path):
    src, cache = _setup(tmp_path)
    _cachestamp.refresh(src, cache)
    _fill(cache)
    st = (src / "network.py").stat()
    os.utime(src / "network.py", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert _cachestamp.refresh(src, cache) is True
    # learner's cache goes too: its code contains network's kernels
    assert not (cache / "learner.learner_tick-5.py311.nbi").exists()


def test_no_cache_dir_or_unwritable_is_harmless(tmp_path):
    src, _ = _setup(tmp_path)
    assert _cachestamp.refresh(src, None) is False
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert _cachestamp.refresh(src, blocker / "sub") is False  # mkdir fails: OSError swallowed


def test_the_episode_kernels_cache_follows_the_kernel_sources():
    # episode_run (rtcldl/sim) links learner_tick (rtcldl/kernels) into its cached code:
    # its directory's stamp must contain the kernels' stamp, so a kernel edit drops it
    from pathlib import Path

    from rtcldl import kernels
    from rtcldl.sim import _episode_kernel

    cache = Path(_episode_kernel.episode_run._cache._cache_path)
    text = (cache / _cachestamp._STAMP).read_text()
    assert text.startswith(kernels.CACHE_STAMP)
    assert "_episode_kernel.py" in text and "network.py" in text
