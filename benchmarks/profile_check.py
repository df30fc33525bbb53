"""Where the wall time of one `smoothid check` goes: imports, check, outputs and report.

    .venv/bin/smoothid simulate vsra --out /tmp/vs/case
    .venv/bin/python benchmarks/profile_check.py /tmp/vs/case
"""

import sys
import time

t0 = time.perf_counter()
import smoothid.check as consistency  # noqa: E402
from smoothid.report.outputs import write_outputs  # noqa: E402

t1 = time.perf_counter()
case = sys.argv[1] if len(sys.argv) > 1 else "/tmp/vs/case"
result = consistency.check(f"{case}/flight.csv", f"{case}/config.toml")
t2 = time.perf_counter()
write_outputs(result, f"{case}/../profile-out")
t3 = time.perf_counter()
e = result.engine
print(f"imports {t1 - t0:.2f} s; check {t2 - t1:.2f} s (engine compile {e.compile_time:.2f} s, "
      f"run {e.run_time:.2f} s); outputs and report {t3 - t2:.2f} s")
