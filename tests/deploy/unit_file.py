"""The shipped systemd unit's entries, for the deploy tests."""

from __future__ import annotations

from pathlib import Path


def unit_entries(repo_root: Path) -> dict[str, list[str]]:
    """``Key=value`` lines of ``autopilot/deploy/hil-autopilot.service``: every value of each key, in order."""
    entries: dict[str, list[str]] = {}
    for line in (repo_root / "autopilot/deploy/hil-autopilot.service").read_text(encoding="utf-8").splitlines():
        if "=" in line and not line.startswith(("#", "[")):
            key, _, value = line.partition("=")
            entries.setdefault(key.strip(), []).append(value.strip())
    return entries
