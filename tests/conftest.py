"""Session set-up: one persistent JAX compilation cache for this test run, shared by the xdist
workers and by the command-line subprocesses the tests start, in a fresh folder, so that a
kernel compiled by one process is loaded by the others and nothing is reused from an earlier
run (or from the user's own cache in ~/.cache)."""

import os
import tempfile

if "SMOOTHID_TEST_CACHE" not in os.environ:  # the controller (or a lone pytest) makes it
    os.environ["SMOOTHID_TEST_CACHE"] = tempfile.mkdtemp(prefix="smoothid-test-cache-")
os.environ["XDG_CACHE_HOME"] = os.environ["SMOOTHID_TEST_CACHE"]
os.environ.pop("SMOOTHID_NO_CACHE", None)

from smoothid.engine.cache import enable_compilation_cache  # noqa: E402

enable_compilation_cache()
