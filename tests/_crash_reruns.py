"""A pytest-xdist scheduler for ``--dist loadfile`` that lets pytest-rerunfailures rerun a
test whose worker crashed.

xdist's file scheduler cannot mark a single test pending again, so pytest-rerunfailures
reports a crashed test failed instead of rerunning it. The scheduler needs no help to run
it again: when a worker dies it puts the unfinished part of that worker's file, the
crashed test included, back in the queue for the next worker. This scheduler
says so (``mark_test_pending`` accepts the test), so the crash is reported as a rerun and
the test's next run decides its outcome. A test that crashes every time still ends the
session: xdist stops restarting workers after ``--max-worker-restart`` crashes.
"""

from xdist.scheduler import LoadFileScheduling


class CrashRerunFileScheduling(LoadFileScheduling):
    """``--dist loadfile`` whose crashed tests can be rerun (see the module docstring)."""

    def mark_test_pending(self, item: str) -> None:
        queued = any(item in unit for unit in self.workqueue.values())
        if not queued:  # the crashed test's file was not requeued: report the crash
            raise NotImplementedError(f"{item} is not queued to run again")


def pytest_xdist_make_scheduler(config, log):
    if config.getvalue("dist") == "loadfile":
        return CrashRerunFileScheduling(config, log)
    return None
