"""MCAP episode logs on Foxglove schemas: ``EpisodeRecorder`` writes, ``read_log``/``read_episodes`` read."""

from pharmapick.recording.reader import (
    EpisodeRecord,
    McapLog,
    McapReadError,
    log_files,
    read_episodes,
    read_log,
    run_metadata,
)
from pharmapick.recording.topics import TOPIC_SCHEMAS
from pharmapick.recording.writer import EpisodeRecorder, next_free_path, package_versions

__all__ = [
    "TOPIC_SCHEMAS",
    "EpisodeRecord",
    "EpisodeRecorder",
    "McapLog",
    "McapReadError",
    "log_files",
    "next_free_path",
    "package_versions",
    "read_episodes",
    "read_log",
    "run_metadata",
]
