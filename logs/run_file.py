"""A new run log's file and what it says about the run before the first record.

The recorder (``logs/recorder.py``) opens its file here: :func:`open_new_file`
creates it exclusively (never overwriting; a directory gets
``<UTC timestamp>-<aircraft>.mcap``, :func:`default_run_path`), and
:func:`start_file` writes what a reader may rely on before any message: the
header, the ``run`` metadata (:func:`run_metadata`: software version, the
digest of the code that flies (:func:`source_digest`), command line, host,
start time, aircraft, run clock), every attachment, and one schema and
channel per topic.
"""

from __future__ import annotations

import json
import os
import re
import socket
import sys
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, BinaryIO

from logs.channels import METADATA_RUN, Channel
from logs.errors import LogError

_MEDIA_TYPES = {".json": "application/json", ".toml": "application/toml", ".txt": "text/plain"}
_SAFE_NAME = re.compile(r"[^A-Za-z0-9_.-]+")


def default_run_path(directory: str | os.PathLike[str], aircraft_name: str, *, now: datetime | None = None) -> Path:
    """``<directory>/<UTC timestamp>-<aircraft>.mcap``, e.g. ``runs/20261213T090102Z-paper.mcap``.

    The timestamp is ``now`` (default: the current UTC time); the aircraft
    name is reduced to letters, digits, ``_``, ``.`` and ``-``. The path may
    exist; :meth:`logs.recorder.McapRecorder.create` picks a free one.
    """
    stamp = (now or datetime.now(UTC)).strftime("%Y%m%dT%H%M%SZ")
    safe = _SAFE_NAME.sub("_", aircraft_name).strip("_.") or "aircraft"
    return Path(directory) / f"{stamp}-{safe}.mcap"


def software_version() -> str:
    """The installed package version, else the one in the source tree's pyproject.toml."""
    from importlib import metadata

    try:
        return metadata.version("hil-autopilot")
    except metadata.PackageNotFoundError:
        pass
    import tomllib

    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    try:
        return str(tomllib.loads(pyproject.read_text())["project"]["version"])
    except (OSError, KeyError, tomllib.TOMLDecodeError):
        return "unknown"


def _media_type(name: str) -> str:
    return _MEDIA_TYPES.get(Path(name).suffix.lower(), "application/octet-stream")


def open_new_file(
    path_or_dir: str | os.PathLike[str] | None, aircraft_name: str, start_utc: datetime
) -> tuple[Path, BinaryIO]:
    """Create the run's file exclusively (``open(..., "xb")``): never overwrite."""
    target = Path("runs") if path_or_dir is None else Path(path_or_dir)
    is_dir = (
        path_or_dir is None
        or target.is_dir()
        or str(path_or_dir).endswith(("/", os.sep))
        or target.suffix.lower() != ".mcap"
    )
    try:
        if not is_dir:
            target.parent.mkdir(parents=True, exist_ok=True)
            try:
                return target, open(target, "xb")
            except FileExistsError:
                raise LogError(f"run log {target} already exists; refusing to overwrite it") from None
        target.mkdir(parents=True, exist_ok=True)
        base = default_run_path(target, aircraft_name, now=start_utc)
        for n in range(1000):
            candidate = base if n == 0 else base.with_name(f"{base.stem}-{n}{base.suffix}")
            try:
                return candidate, open(candidate, "xb")
            except FileExistsError:
                continue
        raise LogError(f"no free run log name like {base} (tried 1000)")
    except OSError as exc:
        raise LogError(f"cannot create run log in {target}: {exc}") from exc


#: The packages whose source is digested into ``source_sha256``.
SOURCE_PACKAGES = ("autopilot", "design", "hil", "logs")


def source_digest(root: Path | None = None, packages: tuple[str, ...] = SOURCE_PACKAGES) -> str:
    """SHA-256 over the ``.py`` files and shipped data of the project's packages.

    ``software_version`` stays the same between commits; this digest does
    not, so a run log says exactly which code flew (replay is bit-identical
    only for the same code). Each file contributes its path relative to
    ``root`` (default: the folder holding the packages) and its bytes, in
    sorted order; ``__pycache__`` is skipped.
    """
    import hashlib

    base = Path(__file__).resolve().parents[1] if root is None else Path(root)
    digest = hashlib.sha256()
    for package in packages:
        files = sorted(
            p for p in (base / package).rglob("*")
            if p.is_file() and p.suffix in (".py", ".toml", ".service") and "__pycache__" not in p.parts
        )
        for path in files:
            digest.update(path.relative_to(base).as_posix().encode() + b"\0")
            digest.update(path.read_bytes())
            digest.update(b"\0")
    return digest.hexdigest()


def run_metadata(
    aircraft_name: str,
    extra: Mapping[str, Any] | None,
    wall_ns0: int,
    mono_ns0: int,
    start_utc: datetime,
    queue_size: int,
) -> dict[str, str]:
    values: dict[str, Any] = {
        "software_version": software_version(),
        "source_sha256": source_digest(),
        "command_line": " ".join(sys.argv),
        "host": socket.gethostname(),
        "start_time_utc": start_utc.isoformat(timespec="milliseconds"),
        "aircraft": aircraft_name,
        "python": sys.version.split()[0],
        **(extra or {}),
        "run_clock_wall_ns": wall_ns0,
        "run_clock_mono_ns": mono_ns0,
        "recorder_queue_size": queue_size,
    }
    return {str(k): str(v) for k, v in values.items()}


def start_file(
    file: BinaryIO,
    *,
    chunk_size_bytes: int,
    channels: tuple[Channel, ...],
    run_metadata: dict[str, str],
    attachments: dict[str, bytes],
    log_time_ns: int,
) -> tuple[Any, dict[str, int], dict[str, bool]]:
    from logs.mcap_writer import McapWriter

    writer = McapWriter(file, chunk_size=chunk_size_bytes)
    writer.start(profile="", library=f"hil-autopilot {software_version()}")
    writer.add_metadata(METADATA_RUN, run_metadata)
    for name, data in attachments.items():
        writer.add_attachment(
            create_time=log_time_ns, log_time=log_time_ns, name=name, media_type=_media_type(name), data=bytes(data)
        )
    channel_ids: dict[str, int] = {}
    encodings: dict[str, bool] = {}
    for channel in channels:
        if channel.schema is None:
            schema_id = 0
        else:
            schema_id = writer.register_schema(
                name=channel.schema_name, encoding="jsonschema", data=json.dumps(channel.schema).encode()
            )
        channel_ids[channel.topic] = writer.register_channel(
            topic=channel.topic,
            message_encoding=channel.message_encoding,
            schema_id=schema_id,
            metadata={"description": channel.description},
        )
        encodings[channel.topic] = channel.schema is None
    file.flush()
    return writer, channel_ids, encodings
