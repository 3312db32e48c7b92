"""Reading episode logs, including files from killed runs.

The reader streams records front to back (``mcap.stream_reader.StreamReader``, no seeking, no reliance on the
summary at the end), validating chunk CRCs. A file whose end is missing (a killed run) is read up to its
last complete chunk and the rest is ignored: ``McapLog.truncated`` says so and no error is raised. An episode
counts once its ``/outcome`` message has been read; the messages of one episode share a log time. A path that
is not an MCAP file, or that is cut inside its magic or header record, raises :class:`McapReadError` with a
one-line message.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.decoder import DecoderFactory
from mcap.exceptions import EndOfFile
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, StreamReader
from mcap.well_known import MessageEncoding
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

from pharmapick.recording import topics

_MAGIC = b"\x89MCAP0\r\n"
_IMAGE_TOPICS = (topics.RGB_TOPIC, topics.DEPTH_TOPIC, topics.ANNOTATIONS_TOPIC)


class McapReadError(Exception):
    """A path that cannot be read as an episode log (missing, not MCAP, truncated in its header)."""


class JsonDecoderFactory(DecoderFactory):
    """Decodes ``json``-encoded messages (mcap ships no JSON decoder)."""

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Callable[[bytes], Any] | None:
        """``json.loads`` for JSON channels, None otherwise."""
        return json.loads if message_encoding == MessageEncoding.JSON else None


@dataclass
class EpisodeRecord:
    """One recorded grasp attempt; images are kept encoded until asked for."""

    episode: int
    step: int
    phase: str
    log_time_ns: int
    grasp: dict[str, Any]
    outcome: dict[str, Any]
    source: Path
    rgb_data: bytes | None = field(default=None, repr=False)
    rgb_format: str = ""
    depth: np.ndarray | None = field(default=None, repr=False)
    annotations: Any = field(default=None, repr=False)
    randomization: dict[str, float] = field(default_factory=dict)
    """The attempt's domain-randomization draws (``/sim/randomization``; empty in logs written before it existed)."""

    @property
    def success(self) -> bool:
        """Whether the attempt lifted the requested drug."""
        return bool(self.outcome.get("success", False))

    @property
    def mispick(self) -> bool:
        """Whether a drug other than the requested one was lifted."""
        return bool(self.outcome.get("mispick", False))

    def rgb(self) -> np.ndarray | None:
        """The RGB image (HxWx3 uint8), decoded from its JPEG/PNG bytes."""
        if not self.rgb_data:
            return None
        bgr = cv2.imdecode(np.frombuffer(self.rgb_data, np.uint8), cv2.IMREAD_COLOR)
        return None if bgr is None else cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


@dataclass
class McapLog:
    """Everything read from one or more episode logs."""

    files: list[Path]
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    topics: dict[str, str] = field(default_factory=dict)
    message_counts: dict[str, int] = field(default_factory=dict)
    episodes: list[EpisodeRecord] = field(default_factory=list)
    metrics: list[dict[str, Any]] = field(default_factory=list)
    incomplete_episodes: int = 0
    truncated: list[Path] = field(default_factory=list)


class _StrictReader:
    """File wrapper whose short reads raise ``EndOfFile``: a cut chunk is then an error, not garbage."""

    def __init__(self, f: Any) -> None:
        self._f = f

    def read(self, n: int = -1) -> bytes:
        data = self._f.read(n)
        if n > 0 and len(data) < n:
            raise EndOfFile()
        return data


def _file_order(path: Path) -> tuple[int, int, str]:
    """episodes.mcap, then episodes-0001.mcap, -0002, ... (the order resumed runs write them), then others."""
    match = re.fullmatch(r"episodes(?:-(\d+))?\.mcap", path.name)
    return (0, int(match[1] or 0), path.name) if match else (1, 0, path.name)


def log_files(path: str | os.PathLike[str]) -> list[Path]:
    """The log files behind PATH: the file itself, or a run directory's ``episodes*.mcap`` in resume order."""
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("episodes*.mcap"), key=_file_order)
        if not files:
            raise McapReadError(f"{path} holds no episodes*.mcap file")
        return files
    if not path.exists():
        raise McapReadError(f"{path} does not exist")
    return [path]


def _check_header(path: Path) -> None:
    try:
        with open(path, "rb") as f:
            head = f.read(MAGIC_SIZE + 9)
    except OSError as exc:
        raise McapReadError(f"{path} cannot be read: {exc.strerror or exc}") from None
    magic = head[:MAGIC_SIZE]
    if magic != _MAGIC[: len(magic)]:
        raise McapReadError(f"{path} is not an MCAP file (bad magic)")
    if len(head) < MAGIC_SIZE + 9:
        raise McapReadError(f"{path} is truncated inside its MCAP header (file has {len(head)} bytes)")


def _iter_file(path: Path, log: McapLog, images: bool) -> Iterator[tuple[str, Message, Any]]:
    """Yield (topic, message, decoded) for every message of the complete chunks of one file."""
    _check_header(path)
    factories = [ProtobufDecoderFactory(), JsonDecoderFactory()]
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, Callable[[bytes], Any] | None] = {}
    seen_header = False
    with open(path, "rb") as f:
        records = StreamReader(_StrictReader(f), validate_crcs=True).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except Exception as exc:  # noqa: BLE001 (a cut or damaged record: the readable part ends here)
                if not seen_header:
                    raise McapReadError(f"{path} is truncated inside its MCAP header") from exc
                log.truncated.append(path)
                break
            if isinstance(record, Header):
                seen_header = True
            elif isinstance(record, Metadata):
                log.metadata.setdefault(record.name, dict(record.metadata))
            elif isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
                schema = schemas.get(record.schema_id)
                log.topics.setdefault(record.topic, schema.name if schema else "")
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    continue
                log.message_counts[channel.topic] = log.message_counts.get(channel.topic, 0) + 1
                if not images and channel.topic in _IMAGE_TOPICS:
                    yield channel.topic, record, None
                    continue
                if record.channel_id not in decoders:
                    schema = schemas.get(channel.schema_id)
                    decoders[record.channel_id] = next(
                        (d for fac in factories if (d := fac.decoder_for(channel.message_encoding, schema))),
                        None,
                    )
                decode = decoders[record.channel_id]
                yield channel.topic, record, decode(record.data) if decode else None
            elif isinstance(record, Footer):
                break


def _start_attempt(path: Path) -> int | None:
    """The attempt count a file's run started from (its metadata's ``start_attempt``; None if not recorded)."""
    with open(path, "rb") as f:
        try:
            for record in StreamReader(_StrictReader(f), validate_crcs=True).records:
                if isinstance(record, Metadata) and record.name == topics.METADATA_NAME:
                    value = record.metadata.get("start_attempt")
                    return int(value) if value not in (None, "", "null") else None
                if isinstance(record, (Message, Footer)):
                    return None
        except Exception:  # noqa: BLE001 (a cut file: no resume point readable)
            return None
    return None


def _cutoffs(files: list[Path]) -> list[int | None]:
    """Per file, the attempt count a later file's run started from (the earliest such), or None.

    A run killed after its last checkpoint logged attempts, evaluations and metrics that the resumed run (the next
    file) logs again from the checkpoint on; records of an earlier file past that point are the abandoned copies.
    A run restarted from nothing in the same directory starts at 0 and supersedes the earlier file entirely."""
    points = [_start_attempt(f) for f in files]
    out: list[int | None] = []
    for i in range(len(files)):
        later = [p for p in points[i + 1 :] if p is not None]
        out.append(min(later) if later else None)
    return out


def _superseded(record: dict[str, Any] | EpisodeRecord, cutoff: int | None) -> bool:
    if cutoff is None:
        return False
    if isinstance(record, EpisodeRecord):
        return record.episode >= cutoff if record.phase == "train" else record.step > cutoff
    return int(record.get("step", 0)) > cutoff


def _iter_log(log: McapLog, images: bool) -> Iterator[EpisodeRecord]:
    """Episodes of every file of ``log``, filling its metadata, topics, counts and metrics on the way; records a
    resumed run logged again (see :func:`_cutoffs`) come from the later file only, so each attempt, evaluation
    episode and metrics step appears once."""
    for file, cutoff in zip(log.files, _cutoffs(log.files), strict=True):
        pending: dict[int, dict[str, Any]] = {}
        for topic, message, decoded in _iter_file(file, log, images):
            if topic == topics.METRICS_TOPIC:
                if not _superseded(decoded, cutoff):
                    log.metrics.append(decoded)
                continue
            parts = pending.setdefault(message.log_time, {})
            parts[topic] = decoded
            if topic != topics.OUTCOME_TOPIC:
                continue
            del pending[message.log_time]
            rgb, depth = parts.get(topics.RGB_TOPIC), parts.get(topics.DEPTH_TOPIC)
            record = EpisodeRecord(
                episode=int(decoded.get("episode", message.sequence)),
                step=int(decoded.get("step", 0)),
                phase=str(decoded.get("phase", "train")),
                log_time_ns=message.log_time,
                grasp=parts.get(topics.GRASP_TOPIC) or {},
                outcome=decoded,
                source=file,
                rgb_data=bytes(rgb.data) if rgb is not None else None,
                rgb_format=rgb.format if rgb is not None else "",
                depth=_depth_array(depth) if depth is not None else None,
                annotations=parts.get(topics.ANNOTATIONS_TOPIC),
                randomization=dict((parts.get(topics.RANDOMIZATION_TOPIC) or {}).get("values", {})),
            )
            if not _superseded(record, cutoff):
                yield record
        log.incomplete_episodes += len(pending)


def _depth_array(msg: Any) -> np.ndarray:
    if msg.encoding != "32FC1":
        raise McapReadError(f"depth encoding {msg.encoding!r} is not supported (expected 32FC1)")
    rows = np.frombuffer(msg.data, dtype="<f4").reshape(msg.height, msg.step // 4)
    return rows[:, : msg.width]


def _open_log(path: str | os.PathLike[str]) -> McapLog:
    files = log_files(path)
    for file in files:  # fail before any work on a bad file, not half way through a directory
        _check_header(file)
    return McapLog(files=files)


def read_episodes(path: str | os.PathLike[str], *, images: bool = True) -> Iterator[EpisodeRecord]:
    """Stream the complete episodes of an episodes.mcap or a run directory (``images=False`` skips images)."""
    return _iter_log(_open_log(path), images)


def read_log(path: str | os.PathLike[str], *, images: bool = False) -> McapLog:
    """Read a whole log into memory: metadata, topics, message counts, episodes and metrics."""
    log = _open_log(path)
    log.episodes = list(_iter_log(log, images))
    return log


def run_metadata(log: McapLog) -> dict[str, Any]:
    """The ``pharmapick`` metadata record with JSON values decoded (``seed``, ``versions``...)."""
    out: dict[str, Any] = {}
    for key, value in log.metadata.get(topics.METADATA_NAME, {}).items():
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out
