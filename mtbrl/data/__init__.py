"""Task batches: the Parquet schema, validated atomic I/O, in-memory sampling, Minari interop."""

from mtbrl.data.batch import MultiTaskBatch, TaskBatch, TaskStreams, Transitions
from mtbrl.data.io import (atomic_path, is_valid_task_batch, read_metadata, read_task_batch,
                           write_atomic_text, write_task_batch)

__all__ = ["TaskBatch", "MultiTaskBatch", "TaskStreams", "Transitions", "atomic_path", "write_atomic_text",
           "write_task_batch", "read_task_batch", "read_metadata", "is_valid_task_batch"]
