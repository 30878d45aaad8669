"""Fault-injection points for the crash tests: publishing can be paused inside its critical window, and a heavy
worker process inside a job (to be killed there).

Production code calls :func:`pause_point` at the places a crash matters (the artifact written but the
manifest not yet; a version staged but not yet claimed). Without the environment variables below it does
nothing; the tests set them to kill a real process there and check that nothing half-written survives.
"""

from __future__ import annotations

import os


def pause_point(stage: str) -> None:
    """Test hook: ``HIDE_TEST_PUBLISH_PAUSE=<seconds>`` sleeps at ``HIDE_TEST_PUBLISH_PAUSE_AT`` (``written``:
    weights written, manifest not yet; ``staged``, the default: both written, version not yet claimed), so a
    test can kill the process inside the critical window. Announces itself on stderr.
    """
    delay = os.environ.get("HIDE_TEST_PUBLISH_PAUSE")
    if delay and os.environ.get("HIDE_TEST_PUBLISH_PAUSE_AT", "staged") == stage:
        import sys
        import time

        print(f"hide: paused after {stage} (HIDE_TEST_PUBLISH_PAUSE)", file=sys.stderr, flush=True)
        time.sleep(float(delay))


def worker_job_pause() -> None:
    """Test hook: ``HIDE_TEST_WORKER_PAUSE=<seconds>`` makes a heavy worker process (``hide.server.worker``)
    sleep at the start of every job, without checking its deadline: a runaway job, for the budget kill."""
    delay = os.environ.get("HIDE_TEST_WORKER_PAUSE")
    if delay:
        import time

        time.sleep(float(delay))
