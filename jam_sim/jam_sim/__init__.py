"""jam_sim: the jamming world as a pure, batched library (and, separately, its ROS node)."""
import hashlib as _hashlib
import importlib.util as _ilu
import os as _os
from pathlib import Path as _Path


def kernel_sources() -> list:
    """The modules that define numba kernels, or helpers they inline (tests/test_structure.py checks
    the list against the source)."""
    files = [_Path(__file__).with_name(n) for n in ("angles.py", "rng.py", "world.py")]
    spec = _ilu.find_spec("jam_agent")
    if spec is not None and spec.submodule_search_locations:
        agent_dir = _Path(list(spec.submodule_search_locations)[0])
        files += [agent_dir / n for n in ("particle_filter.py", "acting.py")]
    return files


def _numba_cache_dir() -> str:
    """A numba cache directory keyed by the source of every module that defines kernels.

    numba's on-disk cache checks only the file of the cached function itself, so a kernel that
    inlines a helper from another module (wrap_scalar, the random streams) would otherwise keep
    running the old helper after it changed.
    """
    digest = _hashlib.sha256()
    for f in kernel_sources():
        if f.exists():
            digest.update(f.read_bytes())
    base = _os.environ.get("XDG_CACHE_HOME") or _os.path.join(_os.path.expanduser("~"), ".cache")
    return _os.path.join(base, "jam", "numba", digest.hexdigest()[:16])


if "NUMBA_CACHE_DIR" not in _os.environ:
    _os.environ["NUMBA_CACHE_DIR"] = _numba_cache_dir()
