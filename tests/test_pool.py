"""gea_api.pool and gea_api.provenance: the worker pool, env cache, provenance and resume identity that
``gea-leaderboard run`` and ``gea-collect`` share (their own tests run them end to end)."""

from __future__ import annotations

import os
from collections import deque

import pytest

from gea_api.pool import EnvCache, JobFailed, WorkerPool
from gea_api.provenance import identity_changes, provenance


class ScriptedRunner:
    """Runs jobs ``(name, what, n)``: ``n`` events, then returns ("ok"), raises ("raise") or exits 3 ("die")."""

    def run(self, job):
        name, what, count = job
        for index in range(count):
            yield ("step", (name, index, os.getpid()))
        if what == "raise":
            raise RuntimeError(f"{name} raised on purpose")
        if what == "die":
            os._exit(3)

    def close(self):
        pass


def run_pool(jobs, workers=1, pipeline_depth=2):
    queue, events, done, failed = deque(jobs), [], [], []
    pool = WorkerPool(workers, ScriptedRunner, pipeline_depth=pipeline_depth)
    pool.run(queue, lambda job: job[0], lambda job, event: events.append((job[0], event[1][1])), failed.append,
             on_done=lambda job, seen: done.append((job[0], len(seen))))
    return events, done, failed


def test_pool_reports_events_done_a_raising_job_and_a_dead_worker_whose_queued_job_still_runs():
    # One worker, two jobs sent ahead: "after" is in the dead worker's pipe when it dies, so it goes
    # back to the queue uncharged and runs on the worker started in its place.
    events, done, failed = run_pool([("a", "ok", 2), ("b", "raise", 1), ("c", "die", 1), ("after", "ok", 1)])
    assert done == [("a", 2), ("after", 1)]
    assert events == [("a", 0), ("a", 1), ("b", 0), ("c", 0), ("after", 0)]
    raised, died = failed
    assert isinstance(raised, JobFailed) and raised.job[0] == "b" and "b raised on purpose" in raised.error
    assert raised.exitcode is None and len(raised.events) == 1
    assert died.job[0] == "c" and died.exitcode == 3 and died.error is None and len(died.events) == 1


def test_pool_retries_added_by_a_callback_run_and_refill_is_asked_until_it_has_nothing():
    queue, seen, batches = deque(), [], [[("x", "ok", 1), ("y", "ok", 1)], [("z", "ok", 1)]]

    def refill():
        return batches.pop(0) if batches else []

    def on_failed(failure):
        queue.append((failure.job[0] + "-retry", "ok", 1))

    WorkerPool(2, ScriptedRunner).run(queue, lambda job: job[0], lambda job, event: seen.append(job[0]), on_failed,
                                      refill=refill)
    assert sorted(seen) == ["x", "y", "z"]
    queue.append(("w", "die", 0))
    WorkerPool(1, ScriptedRunner).run(queue, lambda job: job[0], lambda job, event: seen.append(job[0]), on_failed)
    assert seen[-1] == "w-retry"


def test_pool_stops_when_a_callback_raises():
    def on_event(job, event):
        raise KeyError("stop")

    with pytest.raises(KeyError):
        WorkerPool(1, ScriptedRunner).run(deque([("a", "ok", 1), ("b", "ok", 1)]), lambda job: job[0], on_event,
                                          lambda failure: None)


def test_env_cache_keeps_the_last_keys_and_closes_what_falls_out():
    closed, built = [], []
    cache = EnvCache(2, close=closed.append)

    def build(name):
        return lambda: built.append(name) or name

    assert [cache.get(k, build(k)) for k in ("a", "b", "a", "c")] == ["a", "b", "a", "c"]
    assert built == ["a", "b", "c"] and closed == ["b"]  # "a" was used after "b": "b" fell out
    cache.discard("a")
    cache.discard("never")
    cache.close()
    assert closed == ["b", "a", "c"]


def test_identity_changes_name_each_difference_and_skip_what_an_older_manifest_lacks():
    recorded = {"seed": 0, "split": "train", "render_size": [8, 8]}
    asked = {"seed": 1, "split": "train", "render_size": [16, 16], "max_steps": 5}
    assert [(c.key, c.recorded, c.asked) for c in identity_changes(recorded, asked)] == [
        ("seed", 0, 1), ("render_size", [8, 8], [16, 16])]
    assert identity_changes(asked, asked) == []


def test_provenance_records_commit_packages_and_python():
    record = provenance()
    assert set(record) == {"git_commit", "packages", "python"}
    assert "gymnasium" in record["packages"] and "numpy" in record["packages"]
    assert record["git_commit"] is None or len(record["git_commit"]) == 40
