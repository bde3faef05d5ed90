"""The run-log docs' channel table (docs/run-logs.md) lists every topic and field of logs/channels.py."""

from __future__ import annotations

from pathlib import Path

from logs.channels import ALL_CHANNELS

RUN_LOG_DOCS = Path(__file__).resolve().parents[2] / "docs" / "run-logs.md"


def test_run_log_docs_list_every_channel_and_field() -> None:
    section = RUN_LOG_DOCS.read_text().split("## Channels", 1)[1].split("\n## ", 1)[0]
    rows = {line.split("|")[1].strip(): line for line in section.splitlines() if line.startswith("| `/")}
    for channel in ALL_CHANNELS:
        row = next((line for topics, line in rows.items() if f"`{channel.topic}`" in topics), None)
        assert row is not None, f"{channel.topic} missing from the table of docs/run-logs.md"
        if channel.schema is None:
            continue
        assert f"`{channel.schema_name}`" in row
        for name, prop in channel.schema["properties"].items():
            if prop.get("type") == "object":
                assert f"`{name}.{{{','.join(prop['properties'])}}}`" in row, (channel.topic, name)
            else:
                assert f"`{name}`" in row, (channel.topic, name)
