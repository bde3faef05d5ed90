"""A :class:`~autopilot.config.groups.FlyConfig` from TOML text (written back by ``FlyConfig.to_toml``).

One table per group (``[link]``, ``[timing]``, ...; see :mod:`autopilot.config`).
Unknown keys are refused with the nearest known key suggested
(:func:`design.files.unknown_key`); every refusal is a
:class:`~autopilot.errors.ConfigFileError` (file, key path, value, what is
allowed), the shape of every file a user writes (:mod:`design.files`). A key of the
old flat layout (``rate_hz`` at the top, ``sched_fifo``) in a user's file is
refused naming where it lives now; the ``config.toml`` of a run log written
before the groups (``legacy=True``, :meth:`autopilot.bridge.Bridge.from_texts`)
is read by moving each old key to its place.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields, replace
from typing import Any

from autopilot.config import checks
from autopilot.config.groups import FlyConfig, is_group
from autopilot.errors import ConfigFileError
from design.files import parse_toml, unknown_key

#: The flat keys of the layout before the groups, and where each lives now (``group.key``).
MOVED_KEYS: dict[str, str] = {
    **{k: f"link.{k}" for k in (
        "connect", "source_system", "source_component", "target_system", "target_component", "gcs_system",
        "measurement", "heartbeat_wait_s", "heartbeat_interval_s", "heartbeat_timeout_s", "telemetry_timeout_ticks",
        "signing_key", "signing_link_id", "allow_remote", "reconnect_max_s",
    )},
    **{k: f"timing.{k}" for k in (
        "rate_hz", "lockstep", "lockstep_timeout_s", "sched_policy", "sched_priority", "lock_memory", "cpu_affinity",
        "cpu_dma_latency_us", "spin_us", "spin_adaptive", "spin_max_us", "align_to_telemetry", "tick_on_telemetry",
    )},
    "anti_windup": "law.anti_windup",
    "anti_windup_gain": "law.anti_windup_gain",
    "output": "output.kind",
    "rc": "output.rc",
    "wing_leveller": "output.wing_leveller",
    "log": "logging.run_log",
    "rerun": "logging.rerun",
    "sim_disturbances": "simulator.disturbances",
    "sim_turbulence": "simulator.turbulence",
    "sim_noise": "simulator.noise",
    "sim_seed": "simulator.seed",
    "sched_fifo": "timing.sched_policy",
}
#: Keys whose option is gone, and why; a run log that has one is read without it.
REMOVED_KEYS: dict[str, str] = {
    "warm_tick_path": "the rehearsal of the tick's code before each spin is gone: side by side it did not cut "
    "telemetry-to-command p99 by the 20 % it had to (benchmarks/bench_loop.py, ablation)",
}


def _removed(source: str, path: str, value: Any) -> ConfigFileError:
    why = REMOVED_KEYS[path.rpartition(".")[2]]
    return ConfigFileError(source, path, value, "", problem=f"no longer an option: {why}")


def _moved(source: str, key: str, value: Any) -> ConfigFileError:
    new = MOVED_KEYS[key]
    group, _, name = new.partition(".")
    if key == "sched_fifo":
        return ConfigFileError(source, key, value, '[timing] sched_policy = "fifo"', problem="gone")
    what = f"[{new}] table" if isinstance(value, Mapping) else f"[{group}] {name}"
    return ConfigFileError(source, key, value, new, problem=f"moved: write it as {what}")


def _in_file(source: str, exc: ConfigFileError) -> ConfigFileError:
    """A construction check's error, said of the file ``source``."""
    return ConfigFileError(source, exc.key, exc.value, exc.allowed, problem=exc.problem, suggestion=exc.suggestion)


def _merge(base: Any, data: Any, path: str, source: str) -> Any:
    """``base`` (a config dataclass) with the values of the table ``data`` replacing its own, checked."""
    if not isinstance(data, Mapping):
        raise ConfigFileError(source, path, data, "a table")
    known = [f.name for f in fields(base)]
    values: dict[str, Any] = {}
    for key, value in data.items():
        here = f"{path}.{key}" if path else key
        if key not in known:
            if key in REMOVED_KEYS and path in ("", "timing"):
                raise _removed(source, here, value)
            raise unknown_key(source, here, value, known, error=ConfigFileError)
        current = getattr(base, key)
        values[key] = _merge(current, value, here, source) if is_group(current) else value
    try:
        return replace(base, **values)
    except ConfigFileError as exc:
        raise (exc if source == checks.SOURCE else _in_file(source, exc)) from None


def _is_new_output(key: str, value: Any) -> bool:
    """``output`` is a table now (``[output]``) and was a string (``output = "hil"``) before the groups."""
    return key == "output" and isinstance(value, Mapping)


def _regroup(data: Mapping[str, Any]) -> dict[str, Any]:
    """A run log's ``config.toml`` mapping rearranged into the groups (``sched_fifo = true`` is ``fifo``; the
    keys of removed options, :data:`REMOVED_KEYS`, left out)."""
    grouped: dict[str, Any] = {}
    fifo = data.get("sched_fifo") is True
    for key, value in data.items():
        if key in REMOVED_KEYS:
            continue
        if key == "timing" and isinstance(value, Mapping):
            grouped[key] = {k: v for k, v in value.items() if k not in REMOVED_KEYS}
        elif _is_new_output(key, value):
            grouped.setdefault("output", {}).update(value)
        elif key not in MOVED_KEYS:
            grouped[key] = value
        elif key != "sched_fifo":
            group, _, name = MOVED_KEYS[key].partition(".")
            grouped.setdefault(group, {})[name] = value
    if fifo:
        grouped.setdefault("timing", {})["sched_policy"] = "fifo"
    return grouped


def config_from_mapping(
    data: Mapping[str, Any], *, base: FlyConfig | None = None, source: str = "config", legacy: bool = False
) -> FlyConfig:
    """Build a ``FlyConfig`` from a parsed TOML mapping, on top of ``base``.

    Unknown keys are refused (the nearest known key suggested); old flat keys
    are refused naming their new place, or with ``legacy`` moved there.
    """
    base = FlyConfig() if base is None else base
    if legacy:
        data = _regroup(data)
    for key, value in data.items():
        if key in MOVED_KEYS and not _is_new_output(key, value):
            raise _moved(source, key, value)
    return _merge(base, data, "", source)


def parse_config_toml(
    text: str, *, base: FlyConfig | None = None, source: str = "<config>", legacy: bool = False
) -> FlyConfig:
    """Parse the TOML text of a ``--config`` file (or, ``legacy``, a run log's ``config.toml`` of any age)."""
    data = parse_toml(text, source=source, error=ConfigFileError)
    return config_from_mapping(data, base=base, source=source, legacy=legacy)
