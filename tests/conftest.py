"""Session set-up: one persistent JAX compilation cache for the test runs, shared by the xdist
workers and by the command-line subprocesses the tests start, so that a kernel compiled by one
process is loaded by the others. It lives in ``~/.cache/smoothid-tests`` and is kept between
runs, apart from the user's own cache (``~/.cache/smoothid``): the suite compiles several
hundred kernels, and a second run on the same machine loads them instead (the cold and warm
times are in docs/benchmarks.md). ``SMOOTHID_TEST_FRESH_CACHE=1`` starts from an empty folder,
``SMOOTHID_TEST_CACHE`` names another; JAX keys every entry by the program and its version, so
a changed kernel is compiled anew, never loaded stale."""

import os
import tempfile

if "SMOOTHID_TEST_CACHE" not in os.environ:  # the controller (or a lone pytest) chooses it
    if os.environ.get("SMOOTHID_TEST_FRESH_CACHE"):
        os.environ["SMOOTHID_TEST_CACHE"] = tempfile.mkdtemp(prefix="smoothid-test-cache-")
    else:
        home = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        os.environ["SMOOTHID_TEST_CACHE"] = os.path.join(home, "smoothid-tests")
        os.makedirs(os.environ["SMOOTHID_TEST_CACHE"], exist_ok=True)
os.environ["XDG_CACHE_HOME"] = os.environ["SMOOTHID_TEST_CACHE"]
os.environ.pop("SMOOTHID_NO_CACHE", None)

from smoothid.engine.cache import enable_compilation_cache  # noqa: E402

enable_compilation_cache()


import pytest  # noqa: E402


@pytest.fixture(scope="session")
def vsra_full():
    """The VSRA case of Sec. IV, simulated once per session: ``(simulation, configuration)``
    (seed 0, 145 s at 20 Hz, the Table 1 errors, two radars). Shared: read it, never write."""
    import tomllib

    from smoothid.aircraft.simulate import vsra_case
    from smoothid.io import config_from_dict

    sim = vsra_case(seed=0)
    return sim, config_from_dict(tomllib.loads(sim.config_toml()))


@pytest.fixture(scope="session")
def vsra_full_problem(vsra_full):
    """The check's problem of :func:`vsra_full` (record read, gated, weighted)."""
    from smoothid.check import build_problem
    from smoothid.io import read_record

    sim, cfg = vsra_full
    return build_problem(read_record(sim.data, cfg), cfg)


@pytest.fixture(scope="session")
def vsra_short():
    """The first 60 s of the VSRA case (seed 0): ``(simulation, configuration)``."""
    import tomllib

    from smoothid.aircraft.simulate import vsra_case
    from smoothid.io import config_from_dict

    sim = vsra_case(seed=0, duration=60.0)
    return sim, config_from_dict(tomllib.loads(sim.config_toml()))


#: The files with the longest single items (the real-log checks, the batch clusters, the
#: coloured-error checks), collected first: pytest-xdist's --dist loadfile hands out files in
#: collection order, so a long file taken last would leave one worker alone at the end.
LONGEST_FIRST = ("test_logs_check.py", "test_batch_scheduler.py", "test_logs_onboard.py", "test_coloured.py",
                 "test_batch_local.py", "test_wind_delays.py")


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONGEST_FIRST)))  # stable: files keep their order
