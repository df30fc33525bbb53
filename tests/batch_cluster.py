"""Helpers of the fleet-batch tests: simulated flights, a corrupt one, a shared JAX cache folder,
and a Dask scheduler and workers started as separate processes on 127.0.0.1."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import smoothid

SRC = Path(smoothid.__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
BIASES = ("p.bias", "q.bias", "r.bias", "ax.bias", "ay.bias", "az.bias")
CORRUPT = b"ULog\x01\x12\x35\x01" + bytes(range(256)) * 4  # a ULog signature, then no valid message


def jax_cache(tmp_path_factory) -> Path:
    """One persistent-compilation-cache folder for the workers of every batch test of a run."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    folder = root / "smoothid-batch-jax-cache"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def write_fleet_inputs(folder: Path, seeds=(1, 2), duration: float = 30.0, corrupt: bool = False) -> Path:
    """``<folder>/flights/f<seed>/flight.csv`` (+ ``corrupt.ulg``); returns the common config path."""
    from smoothid.aircraft.simulate import vsra_case

    flights = folder / "flights"
    for s in seeds:
        vsra_case(seed=s, duration=duration).write(flights / f"f{s}")
    for s in seeds:  # keep only the flights in the search; the configuration lives beside them
        (flights / f"f{s}" / "truth.json").unlink()
    config = folder / "config.toml"
    # The simulation's noise levels and radar sites; the gyro and accelerometer biases only: 30 s
    # of the manoeuvre hardly excite phi.scale (seed 2 then needs 100 iterations), and a short,
    # well-posed check (2 iterations) keeps the tests fast.
    text = (flights / f"f{seeds[0]}" / "config.toml").read_text().splitlines()
    text[1] = "parameters = " + json.dumps(list(BIASES))
    config.write_text("\n".join(text) + "\n")
    if corrupt:
        (flights / "corrupt.ulg").write_bytes(CORRUPT)
    return config


def worker_env(cache: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["XDG_CACHE_HOME"] = str(cache)
    env.pop("SMOOTHID_NO_CACHE", None)
    return env


class ProcessCluster:
    """``dask scheduler`` and ``dask worker`` commands, each its own process group, always stopped."""

    def __init__(self, folder: Path, cache: Path, n_workers: int = 2):
        self.folder = folder
        self.env = worker_env(cache)
        self.procs: list[subprocess.Popen] = []
        self.n_workers = n_workers
        self.address = None

    def _start(self, *args, log: str) -> subprocess.Popen:
        out = open(self.folder / log, "wb")
        p = subprocess.Popen([str(BIN / "dask"), *args], env=self.env, stdout=out, stderr=subprocess.STDOUT,
                             start_new_session=True)
        self.procs.append(p)
        return p

    def __enter__(self):
        sched_file = self.folder / "scheduler.json"
        try:
            self._start("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                        "--scheduler-file", str(sched_file), log="scheduler.log")
            deadline = time.monotonic() + 60
            while not sched_file.exists() and time.monotonic() < deadline:
                time.sleep(0.1)
            self.address = json.loads(sched_file.read_text())["address"]
            for i in range(self.n_workers):
                self._start("worker", self.address, "--host", "127.0.0.1", "--nthreads", "1", "--nworkers", "1",
                            "--no-dashboard", "--name", f"w{i}", log=f"worker{i}.log")
        except BaseException:
            self.stop()
            raise
        return self

    def stop(self):
        for p in reversed(self.procs):
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        for p in reversed(self.procs):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(timeout=5)

    def __exit__(self, *exc):
        self.stop()

    def logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-3000:]}" for p in self.folder.glob("*.log"))
