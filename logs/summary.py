"""What ``autopilot log info`` says about a run: a JSON-ready dict and its text form.

``run_info(run)`` checks every chunk (decompress and CRC, ``Run.verify``),
then gathers duration (log clock), ticks and flight time, channels with counts and rates (per
second of the log clock, which is wall time, and per second of flight: in lockstep the two differ by
the speed-up), the
recorder's drops, finished-or-recovered, attachments, and the controller's
hash (the ``sha256`` of the attached controller file, else the ``run``
metadata's ``controller_sha256``). ``format_info`` renders it for people.
"""

from __future__ import annotations

import json
from typing import Any

from logs.channels import ATTACHMENT_CONTROLLER, SETPOINT
from logs.errors import LogFormatError
from logs.reader import Run

_RUN_KEYS = ("aircraft", "software_version", "command_line", "host", "start_time_utc")


def controller_sha256(run: Run) -> str | None:
    """The attached controller file's ``sha256``, else the ``run`` metadata's, else ``None``."""
    attachment = run.attachments.get(ATTACHMENT_CONTROLLER)
    if attachment is not None:
        try:
            document = json.loads(attachment.data)
        except (ValueError, UnicodeDecodeError) as exc:
            raise LogFormatError(f"the controller attachment of {run.path} is not JSON: {exc}") from exc
        if isinstance(document, dict) and isinstance(document.get("sha256"), str):
            return document["sha256"]
    return run.run_metadata.get("controller_sha256")


def _flight(run: Run) -> tuple[int, float | None]:
    """Ticks and flight time (``/setpoint``: last minus first ``flight_time_s``)."""
    if run.counts.get(SETPOINT.topic, 0) == 0:
        return 0, None
    t = run.arrays(SETPOINT.topic, fields=("flight_time_s",))["flight_time_s"]
    return int(len(t)), round(float(t[-1] - t[0]), 6)


def run_info(run: Run) -> dict[str, Any]:
    """Summary of ``run`` (see module docstring); every value is JSON-ready."""
    chunks = run.verify()
    stats = run.recorder_stats()
    ticks, flight_time_s = _flight(run)
    end = run.run_end or {}
    meta = run.run_metadata
    return {
        "file": run.path.name,
        "size_bytes": run.size_bytes,
        "finished": run.finished,
        "recovered": run.recovered,
        "recovery_note": run.recovery_note,
        "chunks_verified": chunks,
        "ended": end.get("ended"),
        **{key: meta.get(key) for key in _RUN_KEYS},
        **({"source_sha256": meta["source_sha256"]} if "source_sha256" in meta else {}),
        "duration_s": round(run.duration_s, 6),
        "ticks": ticks,
        "flight_time_s": flight_time_s,
        "messages": run.message_count,
        "records_written": stats["records"],
        "dropped": stats["dropped"],
        "failed": stats["failed"],
        "controller_sha256": controller_sha256(run),
        "channels": [
            {
                "topic": c.topic,
                "schema": c.schema_name,
                "encoding": c.message_encoding,
                "count": c.count,
                "rate_hz": round(c.rate_hz, 3),
                "per_flight_s": round(c.count / flight_time_s, 3) if flight_time_s else None,
            }
            for c in run.channels
        ],
        "attachments": [
            {"name": a.name, "media_type": a.media_type, "size_bytes": len(a.data)} for a in run.attachments.values()
        ],
        **({"import": _import_info(meta)} if "import_format" in meta else {}),
    }


def _import_info(meta: dict[str, str]) -> dict[str, Any]:
    """What an imported log (``logs.foreign.convert``) says about its origin."""
    return {
        "format": meta["import_format"],
        "source": meta.get("import_source"),
        "source_sha256": meta.get("import_source_sha256"),
        "clock": meta.get("import_clock"),
        "sources": json.loads(meta.get("import_sources", "{}")),
        "missing": json.loads(meta.get("import_missing", "{}")),
    }


def format_info(info: dict[str, Any]) -> str:
    """``run_info`` as aligned text lines."""
    state = "finished" if info["finished"] else f"RECOVERED ({info['recovery_note']})"
    lines = [
        f"file            {info['file']} ({info['size_bytes']} bytes)",
        f"state           {state}" + (f", ended {info['ended']}" if info["ended"] else "")
        + f"; {info['chunks_verified']} chunks verified (CRC)",
        f"aircraft        {info['aircraft']}",
        f"started (UTC)   {info['start_time_utc']}",
        f"duration        {info['duration_s']:.3f} s on the log clock; flight time "
        + (f"{info['flight_time_s']:.3f} s over {info['ticks']} ticks" if info["ticks"] else "- (no ticks)"),
        f"software        {info['software_version']}"
        + (f" (source sha256 {info['source_sha256'][:16]})" if info.get("source_sha256") else ""),
        f"host            {info['host']}",
        f"command line    {info['command_line']}",
        f"controller      sha256 {info['controller_sha256'] or 'unknown (no controller attached)'}",
        f"messages        {info['messages']} (recorder: {info['records_written']} written, "
        f"{info['dropped']} dropped, {info['failed']} failed)",
        "",
        f"{'topic':<20} {'schema':<32} {'count':>9} {'log-clock Hz':>13} {'per flight s':>13}",
    ]
    for c in info["channels"]:
        schema = c["schema"] or f"(raw {c['encoding']})"
        per_flight = "-" if c.get("per_flight_s") is None else f"{c['per_flight_s']:.2f}"
        lines.append(f"{c['topic']:<20} {schema:<32} {c['count']:>9} {c['rate_hz']:>13.2f} {per_flight:>13}")
    lines.append("")
    lines.append("attachments     " + (", ".join(f"{a['name']} ({a['size_bytes']} B)" for a in info["attachments"]) or "none"))
    if "import" in info:
        lines.extend(_format_import(info["import"]))
    return "\n".join(lines)


def _format_import(imported: dict[str, Any]) -> list[str]:
    lines = ["", f"imported from   {imported['source']} ({imported['format']}; {imported['clock']})"]
    lines.extend(f"  {label:<28} {source}" for label, source in sorted(imported["sources"].items()))
    lines.extend(f"  {label:<28} MISSING: {why}" for label, why in sorted(imported["missing"].items()))
    return lines


def _fmt(value: Any, spec: str = ".3f") -> str:
    return "-" if value is None else format(value, spec)


def format_analysis(result: dict[str, Any]) -> str:
    """``analyze`` results (``logs.analysis.analyze_arrays`` plus ``run``/``prediction`` notes) as text."""
    lines = [
        f"run             {result['run']['file']} ({'finished' if result['run']['finished'] else 'RECOVERED'})",
        f"ticks           {result['ticks']} over {result['flight_time_s']:.3f} s, engaged {100 * result['engaged_fraction']:.1f} %",
        f"prediction      {result['prediction']}",
        *([f"steps found     {result['steps_from']}"] if "steps_from" in result else []),
        "",
        "steps (measured | predicted)",
        f"  {'channel':<9} {'t s':>8} {'from':>9} {'to':>9} {'rise s':>15} {'overshoot %':>15} "
        f"{'settle 2% s':>15} {'ss error':>19} {'rms diff':>9}",
    ]
    for step in result["steps"]:
        m, p = step["measured"], step["predicted"] or {}
        lines.append(
            f"  {step['channel']:<9} {step['flight_time_s']:>8.2f} {step['from']:>9.4f} {step['to']:>9.4f} "
            f"{_fmt(m['rise_time_s'], '.2f'):>7} {_fmt(p.get('rise_time_s'), '.2f'):>7} "
            f"{_fmt(m['overshoot_pct'], '.1f'):>7} {_fmt(p.get('overshoot_pct'), '.1f'):>7} "
            f"{_fmt(m['settling_time_s'], '.2f'):>7} {_fmt(p.get('settling_time_s'), '.2f'):>7} "
            f"{_fmt(m['steady_state_error'], '.2e'):>9} {_fmt(p.get('steady_state_error'), '.2e'):>9} "
            f"{_fmt(step['rms_flown_vs_predicted'], '.2e'):>9}"
        )
    if not result["steps"]:
        lines.append("  (no setpoint steps)")
    rms = result["rms_flown_vs_predicted"]
    lines.append("RMS flown - predicted: " + ", ".join(f"{k} {_fmt(v, '.3e')}" for k, v in rms.items()))
    lines.append("")
    lines.append("actuators")
    if "note" in result["actuators"]:  # an imported log: logs.foreign.analysis
        from logs.foreign.analysis import format_imported_actuators

        lines.extend(format_imported_actuators(result["actuators"]))
    for name in ("elevator", "throttle") if "note" not in result["actuators"] else ():
        a = result["actuators"][name]
        lines.append(
            f"  {name:<9} min {_fmt(a['min'], '.4f')} max {_fmt(a['max'], '.4f')} {a['unit']}, "
            f"saturated {a.get('saturated_ticks', 0)} ticks ({_fmt(a.get('saturated_s'), '.2f')} s)"
        )
    if "disengaged_ticks" in result["actuators"] and "note" not in result["actuators"]:
        lines.append(f"  disengaged {result['actuators']['disengaged_ticks']} ticks ({result['actuators']['disengaged_s']:.2f} s)")
    fs = result["failsafes"]
    lines.append("")
    lines.append(f"events          {fs['count']} ({fs['failsafe_count']} failsafe)")
    for e in fs["events"]:
        lines.append(f"  {e['flight_time_s']:>9.3f} s  {e['name']:<10} level {e['level']}  {e['message']}")
    timing = result["loop_timing"]
    lines.append("")
    if timing is None:
        lines.append("loop timing     not recorded")
    else:
        early = f", {timing['early_ticks']} run on their telemetry" if "early_ticks" in timing else ""
        lines.append(f"loop timing     {timing['ticks']} ticks, {timing.get('overruns', 0)} overruns{early} (us)")
        for field in ("lateness_us", "compute_us", "telemetry_to_command_us"):
            pct = timing.get(field)
            if pct:
                lines.append(f"  {field:<24} " + "  ".join(f"{k} {v:.1f}" for k, v in pct.items()))
    return "\n".join(lines)
