"""Writing a measured table into docs/benchmarks.md between markers, replacing the last one."""

import os
import platform
import time
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"


def write_block(name: str, title: str, command: str, body: str) -> None:
    """Put ``body`` between ``<!-- name:start -->`` and ``<!-- name:end -->`` in the doc."""
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    machine = f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}"
    block = f"{start}\nMachine: {machine}. Command: `{command}` ({time.strftime('%Y-%m-%d')}).\n\n{body}\n{end}"
    text = DOC.read_text() if DOC.exists() else "# Benchmarks\n"
    if start in text:
        text = text[: text.index(start)] + block + text[text.index(end) + len(end):]
    else:
        text += f"\n## {title}\n\n{block}\n"
    DOC.write_text(text)
