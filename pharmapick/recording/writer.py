"""``EpisodeRecorder``: grasp attempts written to a zstd-chunked MCAP file as they happen.

Crash safety. MCAP is append-only and a reader can use every complete chunk of a file whose end is missing, so
the recorder writes into the final path directly and closes a chunk only at an episode boundary: a chunk is
finished (compressed, written and the file object flushed to the OS) once it holds ``chunk_size`` bytes,
``max_episodes_per_chunk`` episodes, or has been open ``flush_every_s`` seconds. A run killed at any moment
therefore loses at most the episodes of the open chunk (with the defaults and 256x256 RGB-D: ~4 episodes).

Timestamps. Every message of one episode shares one log time (wall clock ``time.time_ns()``, forced to be
strictly increasing within a file), which is also the protobuf ``timestamp`` of its images and annotations, so
Foxglove's image panel pairs an image with its annotations and a reader can group an episode by log time. The
MCAP ``sequence`` of every episode message is the episode index.

Cost. With ``background=True`` (the default) ``record_episode`` only snapshots its inputs and hands them to
one writer thread, which encodes the JPEG, builds the protobuf messages and compresses chunks (OpenCV and zstd
release the GIL). A bounded queue (``queue_size`` episodes) applies back-pressure; the queued episodes are
also at risk on a kill. ``background=False`` does all the work in the caller.

Existing files. MCAP cannot be appended to: an existing path raises ``FileExistsError`` unless
``overwrite=True``; a resumed run picks a fresh name with :func:`next_free_path` (``episodes-0001.mcap``).
"""

from __future__ import annotations

import json
import math
import os
import queue
import threading
import time
from collections.abc import Mapping, Sequence
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from pharmapick import __version__
from pharmapick.recording import topics
from pharmapick.recording.annotations import build_annotations

RecordMode = Literal["all", "every_n", "eval_only"]
MODES: tuple[str, ...] = ("all", "every_n", "eval_only")
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
_VERSIONED_PACKAGES = ("pharmapick", "torch", "torchrl", "tensordict", "robosuite", "mujoco", "numpy", "mcap")


def package_versions(names: Sequence[str] = _VERSIONED_PACKAGES) -> dict[str, str]:
    """Installed versions of the packages that matter for reproducing a run (missing ones are skipped)."""
    versions = {}
    for name in names:
        try:
            versions[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            continue
    return versions


def _alive(pid: int) -> bool:
    """Whether a process with this id runs (signal 0 checks without signalling)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def next_free_path(directory: str | os.PathLike[str], stem: str = "episodes") -> Path:
    """``DIR/episodes.mcap`` if free, else the first free ``DIR/episodes-0001.mcap``, ``-0002``, ..."""
    directory = Path(directory)
    candidate = directory / f"{stem}.mcap"
    i = 0
    while candidate.exists():
        i += 1
        candidate = directory / f"{stem}-{i:04d}.mcap"
    return candidate


def _json_value(value: Any) -> Any:
    """Plain JSON for numpy/torch scalars and arrays; NaN/inf become null (strict JSON has neither)."""
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, Mapping):
        return {str(k): _json_value(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_value(v) for v in value]
    if isinstance(value, bool | int | str) or value is None:
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    return str(value)


def _json_bytes(payload: Mapping[str, Any]) -> bytes:
    """Compact, strict JSON bytes of a message payload."""
    return json.dumps(_json_value(payload), separators=(",", ":")).encode()


def _metadata_strings(metadata: Mapping[str, Any]) -> dict[str, str]:
    """MCAP metadata values must be strings: strings stay as they are, everything else becomes JSON."""
    return {
        str(k): v if isinstance(v, str) else json.dumps(_json_value(v), sort_keys=True) for k, v in metadata.items()
    }


class EpisodeRecorder:
    """Context manager writing grasp attempts (images, annotations, grasp, outcome) and metrics to MCAP."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: Mapping[str, Any] | None = None,
        mode: RecordMode = "all",
        every: int = 1,
        image_format: Literal["jpeg", "png"] = "jpeg",
        jpeg_quality: int = 90,
        compression: Literal["zstd", "lz4", "none"] = "zstd",
        chunk_size: int = 1 << 20,
        max_episodes_per_chunk: int = 8,
        flush_every_s: float = 10.0,
        background: bool = True,
        queue_size: int = 4,
        overwrite: bool = False,
    ) -> None:
        if mode not in MODES:
            raise ValueError(f"recording mode {mode!r} is not one of {', '.join(MODES)}")
        if every < 1 or (mode == "all" and every != 1):
            raise ValueError(f"every={every} needs mode='every_n' and every >= 1 (mode={mode!r})")
        if image_format not in ("jpeg", "png"):
            raise ValueError(f"image_format {image_format!r} is not one of jpeg, png")
        if compression not in _COMPRESSION:
            raise ValueError(f"compression {compression!r} is not one of {', '.join(_COMPRESSION)}")
        self.path = Path(path)
        self.mode, self.every = mode, every
        self.image_format = image_format
        self._encode_params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if image_format == "jpeg" else []
        self._chunk_size, self._max_episodes, self._flush_every_s = (
            chunk_size,
            max_episodes_per_chunk,
            flush_every_s,
        )
        if self.path.exists() and not overwrite:
            raise FileExistsError(
                f"{self.path} already exists and MCAP files cannot be appended to: pass overwrite=True "
                f"or record into a new file such as {next_free_path(self.path.parent, self.path.stem)}"
            )
        # The header is written to a hidden staging name and published once it is on disk, so a run killed while
        # opening leaves no headerless file behind; staging files of dead processes (such kills) are removed here.
        for stale in self.path.parent.glob(f".{self.path.stem.split('-')[0]}*.mcap.partial-*"):
            if not _alive(int(stale.name.rsplit("-", 1)[1])):
                stale.unlink(missing_ok=True)
        staging = self.path.with_name(f".{self.path.name}.partial-{os.getpid()}")
        self._file = open(staging, "wb")  # noqa: SIM115 (closed in close())
        # The writer never closes a chunk by itself (huge chunk_size): _end_chunk_if_due closes chunks at
        # episode boundaries so that a chunk holds whole episodes.
        self._writer = Writer(self._file, chunk_size=1 << 62, compression=_COMPRESSION[compression])
        self._writer.start(library=f"pharmapick/{__version__} mcap-python")
        meta = {"format_version": topics.LOG_FORMAT_VERSION, "recording_mode": mode, "every": every}
        meta.update(metadata or {})
        meta.setdefault("versions", package_versions())
        self._writer.add_metadata(topics.METADATA_NAME, _metadata_strings(meta))
        self._channels = self._register_channels()
        self._writer.flush()  # header, metadata, schemas and channels reach the disk before any episode
        self._file.flush()
        os.fsync(self._file.fileno())
        try:
            if overwrite:
                os.replace(staging, self.path)
            else:
                os.link(staging, self.path)  # atomic and refuses an existing file; MCAP has no append
                staging.unlink()
        except FileExistsError:
            self._file.close()
            staging.unlink(missing_ok=True)
            raise FileExistsError(f"{self.path} appeared while opening it: record into a new file") from None
        self._last_time_ns = 0
        self._open_bytes = self._open_episodes = 0
        self._open_since = time.monotonic()
        self.episodes_written = 0
        self._closed = False
        self._error: BaseException | None = None
        self._queue: queue.Queue[tuple[Any, ...] | None] | None = None
        if background:
            self._queue = queue.Queue(maxsize=queue_size)
            self._thread = threading.Thread(target=self._drain, name=f"EpisodeRecorder({self.path.name})", daemon=True)
            self._thread.start()

    def _register_channels(self) -> dict[str, int]:
        channels = {}
        for topic, cls in topics.PROTOBUF_TOPICS.items():
            fds = build_file_descriptor_set(cls).SerializeToString()
            schema_id = self._writer.register_schema(cls.DESCRIPTOR.full_name, SchemaEncoding.Protobuf, fds)
            channels[topic] = self._writer.register_channel(topic, MessageEncoding.Protobuf, schema_id)
        for topic, schema in topics.JSON_TOPICS.items():
            data = topics.schema_bytes(schema)
            schema_id = self._writer.register_schema(schema["title"], SchemaEncoding.JSONSchema, data)
            channels[topic] = self._writer.register_channel(topic, MessageEncoding.JSON, schema_id)
        return channels

    def wants(self, episode: int, phase: str) -> bool:
        """Whether ``record_episode`` would write this episode (lets callers skip rendering work): every
        evaluation episode in every mode; training episodes all, one in ``every`` or none (eval_only)."""
        if phase == "eval" or self.mode == "all":
            return True
        return self.mode == "every_n" and episode % self.every == 0

    def record_episode(
        self,
        *,
        episode: int,
        step: int,
        phase: Literal["train", "eval"],
        rgb: np.ndarray,
        depth: np.ndarray | None,
        detections: Sequence[Mapping[str, Any]],
        candidates: np.ndarray | None,
        chosen: int,
        grasp: Mapping[str, Any],
        outcome: Mapping[str, Any],
        randomization: Mapping[str, float] | None = None,
    ) -> bool:
        """Write one grasp attempt (RGB HxWx3 uint8, depth HxW metres; ``randomization``: the attempt's draws, to
        ``/sim/randomization``); False when the mode skips it."""
        self._check_open()
        if phase not in ("train", "eval"):
            raise ValueError(f"phase {phase!r} is not one of train, eval")
        if not self.wants(episode, phase):
            return False
        rgb = np.asarray(rgb)
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"rgb must be an HxWx3 uint8 array, got {rgb.dtype} {rgb.shape}")
        ids = {"episode": int(episode), "step": int(step), "phase": phase}
        # Snapshot everything now: the caller may reuse its buffers while the writer thread works.
        job = (
            self._next_time_ns(),
            int(episode),
            np.array(rgb),
            None if depth is None else np.array(depth, dtype="<f4"),
            [dict(d) for d in detections],
            None if candidates is None else np.array(candidates, dtype=np.float64),
            int(chosen),
            _json_bytes({**ids, **grasp}),
            _json_bytes({**ids, **outcome}),
            None if randomization is None else _json_bytes({**ids, "values": dict(randomization)}),
        )
        self._submit(self._write_episode, job)
        return True

    def record_metrics(self, step: int, metrics: Mapping[str, Any]) -> None:
        """Write scalar metrics (``train/...``, ``eval/...``, ``time/...``) at a step to /train/metrics."""
        self._check_open()
        data = _json_bytes({"step": int(step), "metrics": dict(metrics)})
        self._submit(self._write_metrics, (self._next_time_ns(), data))

    def flush(self) -> None:
        """Close the open chunk and push it to the OS, so a kill from now on cannot lose it."""
        self._check_open()
        self._submit(self._flush_chunk, ())
        if self._queue is not None:
            self._queue.join()
        self._raise_worker_error()

    def close(self) -> None:
        """Finish the file (last chunk, index, footer) and close it; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._queue is not None:
                self._queue.put(None)
                self._thread.join()
            self._writer.finish()
        finally:
            self._file.close()
        self._raise_worker_error()

    def __enter__(self) -> EpisodeRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals: everything below runs on the writer thread when background=True --------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"EpisodeRecorder for {self.path} is closed")
        self._raise_worker_error()

    def _raise_worker_error(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise RuntimeError(f"writing {self.path} failed: {error}") from error

    def _submit(self, fn: Any, args: tuple[Any, ...]) -> None:
        if self._queue is None:
            fn(*args)
        else:
            self._queue.put((fn, args))

    def _drain(self) -> None:
        assert self._queue is not None
        while (item := self._queue.get()) is not None:
            fn, args = item
            try:
                if self._error is None:  # after a failure, drop the rest: the file ends at its last good chunk
                    fn(*args)
            except BaseException as exc:  # noqa: BLE001 (re-raised on the caller's thread)
                self._error = exc
            finally:
                self._queue.task_done()
        self._queue.task_done()

    def _next_time_ns(self) -> int:
        self._last_time_ns = max(time.time_ns(), self._last_time_ns + 1)
        return self._last_time_ns

    def _write(self, topic: str, data: bytes, log_time: int, sequence: int = 0) -> None:
        self._writer.add_message(self._channels[topic], log_time, data, log_time, sequence)
        self._open_bytes += len(data)

    def _write_episode(
        self,
        t: int,
        episode: int,
        rgb: np.ndarray,
        depth: np.ndarray | None,
        detections: list[dict[str, Any]],
        candidates: np.ndarray | None,
        chosen: int,
        grasp: bytes,
        outcome: bytes,
        randomization: bytes | None = None,
    ) -> None:
        stamp = Timestamp(seconds=t // 1_000_000_000, nanos=t % 1_000_000_000)
        ext = ".jpg" if self.image_format == "jpeg" else ".png"
        ok, encoded = cv2.imencode(ext, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), self._encode_params)
        if not ok:
            raise ValueError(f"could not encode an RGB image of shape {rgb.shape} as {self.image_format}")
        rgb_msg = CompressedImage(
            timestamp=stamp, frame_id=topics.CAMERA_FRAME, data=encoded.tobytes(), format=self.image_format
        )
        self._write(topics.RGB_TOPIC, rgb_msg.SerializeToString(), t, episode)
        if depth is not None:
            h, w = depth.shape[:2]
            depth_msg = RawImage(
                timestamp=stamp,
                frame_id=topics.CAMERA_FRAME,
                width=w,
                height=h,
                encoding="32FC1",
                step=4 * w,
                data=depth.tobytes(),
            )
            self._write(topics.DEPTH_TOPIC, depth_msg.SerializeToString(), t, episode)
        ann = build_annotations(stamp, detections, candidates, chosen, episode)
        self._write(topics.ANNOTATIONS_TOPIC, ann.SerializeToString(), t, episode)
        self._write(topics.GRASP_TOPIC, grasp, t, episode)
        if randomization is not None:
            self._write(topics.RANDOMIZATION_TOPIC, randomization, t, episode)
        # /outcome is written last: a reader counts an episode as complete once it has read it.
        self._write(topics.OUTCOME_TOPIC, outcome, t, episode)
        self.episodes_written += 1
        self._open_episodes += 1
        self._end_chunk_if_due()

    def _write_metrics(self, t: int, data: bytes) -> None:
        self._write(topics.METRICS_TOPIC, data, t)
        self._end_chunk_if_due()

    def _end_chunk_if_due(self) -> None:
        if (
            self._open_bytes >= self._chunk_size
            or self._open_episodes >= self._max_episodes
            or time.monotonic() - self._open_since >= self._flush_every_s
        ):
            self._flush_chunk()

    def _flush_chunk(self) -> None:
        self._writer.flush()  # finishes the chunk and flushes the file object to the OS
        self._open_bytes = self._open_episodes = 0
        self._open_since = time.monotonic()
