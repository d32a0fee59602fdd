"""The records of Ray Tune's logs that the `mtbrl` command hides: hints that name Tune's own
Python API where the CLI says how to continue, and one harmless error Tune logs after a restore."""

from __future__ import annotations

import logging


class _HideTuneRestoreHints(logging.Filter):
    """Tune's messages on Ctrl-C and on restore name its own Python API (Tuner.restore) or
    list unreported trials as errors; the CLI says how to continue instead."""

    HIDDEN = ("Resume experiment with", "Trials did not complete", "Stop signal received",
              "Failed to fetch metrics")

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        return not any(h in message for h in self.HIDDEN)


class _HideStaleCheckpointError(logging.Filter):
    """After a driver was killed, Tune's restored state still lists the checkpoint it had just
    deleted (num_to_keep) but not yet recorded; deleting it again on the first new checkpoint
    raises FileNotFoundError, which Tune logs as an ERROR traceback and then carries on with the
    trial (the newer checkpoints are intact). That one harmless record is dropped."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        stale = (isinstance(exc, FileNotFoundError) and "Path not found" in str(exc)
                 and "checkpoint_" in str(exc))
        return not (stale and str(record.msg).startswith("Trial %s: Error handling checkpoint"))


def quiet_tune() -> None:
    for name in ("ray.tune.tune", "ray.tune.analysis.experiment_analysis"):
        logging.getLogger(name).addFilter(_HideTuneRestoreHints())
    logging.getLogger("ray.tune.execution.tune_controller").addFilter(_HideStaleCheckpointError())
