# SPDX-License-Identifier: GPL-2.0-or-later
"""Which path the engine runs: numba's compiled kernels (kernels.py) or numpy, chosen once.

numba is optional: where it is installed and AHT_NUMBA is not "0" the kernels run, giving
exactly the numpy path's output; where it is missing or fails to compile, the numpy path runs
and describe() says why. numba is imported here only, lazily: a run that never measures a
triangle (a refusal, a command on a hierarchy) does not pay for its import.

A run (pipeline.run) on a DEM of fewer than MIN_POSTS posts takes the numpy path unless
AHT_NUMBA is "1": loading numba and the cached kernels (~0.6 s), let alone compiling them once
(~7 s), costs more than they save there. build_hierarchy called alone takes the chosen path.

Compiled code is cached (numba's cache=True) in NUMBA_CACHE_DIR when set, else in the folder
given to set_cache_folder (the plugin gives its QGIS profile's; in $AHT_NUMBA_CACHE_DIR), else
in the user's cache ($XDG_CACHE_HOME or ~/.cache)/aht/numba. Where no such folder is writable,
or numba fails with it, the kernels are compiled in every process without a cache: slower to
start, never the numpy path for that.
"""
import contextlib
import os
import sys
import tempfile

# set_cache_folder's folder, in the environment so that spawned worker processes inherit it.
FOLDER_VARIABLE = "AHT_NUMBA_CACHE_DIR"
_chosen = None  # (kernels module or None, description), once chosen
_run = None  # the same, for the run going on (for_run), or set by running()
# Where the kernels pay for their loading, measured on N44W072 and the demo DEM (README, Speed).
MIN_POSTS = 250_000
_caching = None  # the cache folder the kernels were defined with (None: no cache)


def set_cache_folder(folder):
    """Cache the compiled kernels in `folder` (unless NUMBA_CACHE_DIR says otherwise); to be
    called before the first run of the engine."""
    os.environ[FOLDER_VARIABLE] = folder


def cache_folder():
    """The folder where compiled kernels are cached, created if needed; None where it is not writable."""
    folder = os.environ.get("NUMBA_CACHE_DIR") or os.environ.get(FOLDER_VARIABLE) or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "aht", "numba")
    try:
        os.makedirs(folder, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError:
        return None
    return folder


def cold():
    """Whether the kernels would be compiled: numba is installed, AHT_NUMBA is not "0", and a
    writable cache folder holds none of them yet (pipeline.warm_engine_in_background)."""
    import importlib.util
    if os.environ.get("AHT_NUMBA", "").strip() == "0" or importlib.util.find_spec("numba") is None:
        return False
    folder = cache_folder()
    return folder is not None and not any(name.startswith("kernels.measure_small")
                                          for _, _, names in os.walk(folder) for name in names)


def caching():
    """kernels.py's cache flag: whether a cache folder was found (numba raises at definition
    time for cache=True without a writable folder)."""
    return _caching is not None


def kernels():
    """The compiled kernels module, or None: run the numpy path."""
    return (_run or _choose())[0]


def describe():
    """One line for the log: the path the engine runs, and how to get numba where it is missing."""
    return (_run or _choose())[1]


@contextlib.contextmanager
def for_run():
    """A run's block; it yields choose(posts), which sets the path for the rest of the block by
    the DEM's size (MIN_POSTS) and returns describe()'s line."""
    global _run
    saved = _run

    def choose(posts):
        global _run
        if saved is None:  # running() decides, if it has
            forced = os.environ.get("AHT_NUMBA", "").strip() in ("0", "1")
            _run = (None, f"engine: numpy (a DEM of {posts:,} posts, under the {MIN_POSTS:,} from which "
                          "numba's kernels pay for their loading)") if posts < MIN_POSTS and not forced else None
        return describe()
    try:
        yield choose
    finally:
        _run = saved


def _choose():
    global _chosen
    if _chosen is None:
        _chosen = _load()
    return _chosen


def _load():
    if os.environ.get("AHT_NUMBA", "").strip() == "0":
        return None, "engine: numpy (AHT_NUMBA=0)"
    try:
        import numba
    except ImportError:
        return None, ("engine: numpy (numba not installed: apt install python3-numba, "
                      "or pip install numba in QGIS's Python, makes it faster)")
    except Exception as e:  # a numba that does not work with this numpy, for example
        return None, f"engine: numpy (numba could not be imported: {type(e).__name__}: {e})"
    global _caching
    _caching = cache_folder()
    try:
        try:
            module = _define(numba)
            _warm_up(module)
        except Exception:
            if _caching is None:
                raise
            # A cache numba refuses or cannot read: compile without it rather than fall back to numpy.
            _caching = None
            sys.modules.pop(f"{__package__}.kernels", None)
            module = _define(numba)
            _warm_up(module)
    except Exception as e:  # a numba or LLVM that cannot compile here: numpy gives the same output
        return None, f"engine: numpy (numba {numba.__version__} failed: {type(e).__name__}: {e})"
    threads = _use_threads(numba, module)
    where = f"cached in {_caching}" if _caching else "no usable cache folder: compiled in each run"
    on = f"{threads} threads" if threads > 1 else "one thread"
    return module, f"engine: numba {numba.__version__} kernels on {on} ({where})"


def _use_threads(numba, module):
    """Set module.measure_posts: measure_small_threads where numba runs it on a thread-safe layer
    (OpenMP or TBB: QGIS runs algorithms in threads, and numba documents its own workqueue as
    unsafe from several threads) with more than one thread, else measure_small. Returns the
    threads it runs on."""
    if numba.config.NUMBA_NUM_THREADS > 1:
        if not os.environ.get("NUMBA_THREADING_LAYER"):
            numba.config.THREADING_LAYER = "threadsafe"
        try:
            threads = numba.get_num_threads()  # launches the layer: numba raises if none is thread-safe
            if numba.threading_layer() in ("omp", "tbb"):
                def measure_posts(*args):
                    module.measure_small_threads(*args, threads)
                _warm_up(module, measure_posts)
                return threads
        except Exception:  # no thread-safe layer here, or it failed
            pass
    module.measure_posts = module.measure_small
    return 1


@contextlib.contextmanager
def running(module):
    """Run the kernels `module` (None: the numpy path) inside the block: for the tests, which
    compare both paths in one process."""
    global _run
    saved = _run
    _run = (module, "engine: numba kernels" if module is not None else "engine: numpy")
    try:
        yield
    finally:
        _run = saved


def _define(numba):
    """Import kernels.py with numba's cache folder set to ours while its functions are defined
    (numba picks a function's cache locator then), without changing it for other numba users."""
    import importlib
    config = numba.core.config
    saved = config.CACHE_DIR
    config.CACHE_DIR = _caching or saved
    try:
        return importlib.import_module(".kernels", __package__)
    finally:
        config.CACHE_DIR = saved


def _warm_up(module, measure=None):
    """Compile (or load from the cache) every kernel now, on the argument types of a run, so
    that a numba that cannot compile is found before the run depends on it. measure: the
    measuring kernel to compile (None: measure_small)."""
    import numpy as np
    from .raster_stats import Grid, triangle_stats
    grid = Grid(np.arange(16.0).reshape(4, 4), np.ones((4, 4), bool), (1.0, 1.0))
    R, C = np.array([[0, 3, 3]]), np.array([[0, 0, 3]])
    module.measure_posts = measure or module.measure_small
    triangle_stats(grid, R, C, np.zeros((1, 3)), np.zeros((1, 3), bool), np.ones((1, 3), bool), kernels=module)
    if measure is not None:
        return
    # Two triangles of a square, (0, 1, 2) and (0, 2, 3), across their diagonal: as flips._candidates passes them.
    ids, pr, pc = np.arange(2), np.array([0, 3, 3, 0]), np.array([0, 0, 3, 3])
    N = np.array([[-1, -1, 1], [-1, -1, 0]], np.int32)
    NE = np.array([[0, 0, 2], [0, 0, 2]], np.int8)
    V = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    found, gain = module.flip_candidates(ids, N, NE, np.zeros(2, np.int32), V, pr, pc, np.arange(2, dtype=np.int32),
                                         -1, -1, True, 1.0, 1.0, 1e-12)
    module.independent(found[0], found[1], gain)
    err, arg = np.zeros((2, 4)), np.zeros((2, 4), np.int32)
    module.failing(ids, err, N, NE, 1.0)
    module.region_errors(ids, err, arg, N, NE)
    module.sliver(pr[V], pc[V], 1.0, 1.0, 20.0)
    module.thin_longest(ids, V, pr, pc, 1.0, 1.0, 20.0, 2.0)
    module.twice_area(ids, V, pr, pc)
    # The first triangle split on its first two edges (posts 4 and 13 of a 4 x 4 grid), its diagonal chosen.
    from .geometry import EQUILATERAL
    from .patterns import NONE, TWO_A, TWO_B, KERNEL_TABLES
    module.choose_and_check(ids[:1], np.array([TWO_A], np.int8), np.zeros(1, np.int64), pr[V[:1]], pc[V[:1]],
                            np.array([[4, 13, -1]]), np.array([-1]), np.zeros((1, 3), bool), 4, 1.0, 1.0, EQUILATERAL,
                            KERNEL_TABLES[0], TWO_A, TWO_B, NONE)
    module.compact(ids, np.arange(2, dtype=np.int32), V.copy(), N.copy(), NE.copy(), err, arg, np.zeros(2),
                   *(np.zeros(2, t) for t in (np.int32, np.int32, np.int32, np.int8)))
    # The first triangle split at its centre into three, its neighbour across edge 2 unsplit.
    from .patterns import CENTRE, N_CHILDREN, SPLIT_CODE
    V, N, NE = np.vstack([V, np.zeros((3, 3), np.int32)]), np.vstack([N, np.zeros((3, 3), np.int32)]), \
        np.vstack([NE, np.zeros((3, 3), np.int8)])
    module.link_children(ids[:1], np.array([CENTRE], np.int8), np.zeros(1, np.int64), np.zeros((1, 3), bool),
                         np.full((1, 3), -1, np.int32), np.array([4], np.int32), V, N, NE, np.zeros(5, np.int32),
                         np.zeros(5, np.int8), np.arange(2, dtype=np.int32), 2, N_CHILDREN, SPLIT_CODE, *KERNEL_TABLES)
