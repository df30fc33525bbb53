"""``smoothid.batch`` on a real ``distributed.LocalCluster`` (processes, 2 workers): an interrupted
batch keeps what finished and the rerun does the rest, a touched input alone is redone, and
workers reuse compiled kernels (a second record of the same shape lowers nothing)."""

import os

import pandas as pd
import pytest
from batch_cluster import jax_cache, worker_env, write_fleet_inputs

import smoothid
from smoothid.batch import BatchInterrupted

SEEDS = (1, 2)


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    from distributed import Client, LocalCluster

    env = worker_env(jax_cache(tmp_path_factory))
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                           env={k: env[k] for k in ("PYTHONPATH", "XDG_CACHE_HOME")})
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def runs(client, tmp_path_factory):
    folder = tmp_path_factory.mktemp("local")
    config = write_fleet_inputs(folder, SEEDS)
    out = folder / "out"
    flights = folder / "flights"

    def stop_after_first(p):
        if p.done + p.failed >= 1:
            raise KeyboardInterrupt

    with pytest.raises(BatchInterrupted) as stopped:
        smoothid.batch(flights, config, out, client=client, progress=stop_after_first)
    first = stopped.value.result
    first_table = pd.read_parquet(out / "fleet.parquet")
    rest = smoothid.batch(flights, config, out, client=client)
    touched = flights / "f2" / "flight.csv"
    os.utime(touched)  # now: newer than its outputs, written before
    seen = []
    again = smoothid.batch(flights, config, out, client=client, progress=seen.append)
    return dict(out=out, first=first, first_table=first_table, rest=rest, again=again, seen=seen)


def test_an_interrupted_batch_keeps_what_finished(runs):
    first, rest = runs["first"], runs["rest"]
    assert first.interrupted and len(first.ran) == 1
    done = first.ran[0]
    # the fleet files were written with the finished flight
    assert runs["first_table"]["flight"].unique().tolist() == [done]
    # the rerun does not repeat it, and between them every flight is done
    assert done in rest.kept and done not in rest.ran
    assert sorted(rest.ran + rest.kept) == ["f1/flight", "f2/flight"]
    assert set(rest.fleet["status"]) == {"ok"}
    for name in ("f1/flight", "f2/flight"):
        assert (runs["out"] / name / "report.html").is_file()


def test_a_newer_input_alone_is_run_again(runs):
    again = runs["again"]
    assert again.ran == ["f2/flight"] and again.kept == ["f1/flight"]
    pd.testing.assert_frame_equal(again.fleet, runs["rest"].fleet)  # same data, same rows


def test_progress_counts_running_and_finished_flights(runs):
    seen = runs["seen"]
    assert seen[0].total == 1 and seen[0].kept == 1 and seen[0].done == 0
    assert max(p.running for p in seen) == 1  # the worker said it started
    assert (seen[-1].done, seen[-1].failed, seen[-1].running, seen[-1].last) == (1, 0, 0, "f2/flight")
    assert seen[-1].workers == 2


def test_workers_reuse_compiled_kernels(runs, client):
    from smoothid.batch.worker import history

    reported = pd.concat([runs["first"].runs, runs["rest"].runs, runs["again"].runs], ignore_index=True)
    assert (reported["status"] == "ok").all()
    # Every flight each worker ran, including one whose result the interrupted batch dropped:
    # at least three flights on two workers, so some worker ran two records of one shape.
    per_worker = client.run(history)
    assert max(len(h) for h in per_worker.values()) >= 2, per_worker
    for h in per_worker.values():
        # Same channels, same length, same worker: nothing lowered or compiled after the first.
        assert all(r["lowerings"] == 0 and r["compilations"] == 0 for r in h[1:]), per_worker
        assert not h or h[0]["lowerings"] > 0  # the counters count: a worker's first flight compiles
    assert set(reported["worker"]) <= set(per_worker)
