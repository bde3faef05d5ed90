"""The loop's own files attached to a run log, read back by the loop's own parsers.

A run log carries the ``scenario.toml`` and ``config.toml`` the loop flew
(``logs/channels.py`` names the attachments). ``logs/`` reads, writes and
analyses logs and does not import the loop, so what needs those files parsed
is worked out here and handed to ``logs`` as plain data:
:func:`sent_disturbances` gives analyze the impulse disturbances the vehicle
was sent. (Replay, which rebuilds the whole loop from them, is
``autopilot/replay.py``.)
"""

from __future__ import annotations

from autopilot.config import parse_config_toml
from autopilot.errors import AutopilotError
from autopilot.scenario import parse_scenario_toml
from logs.channels import ATTACHMENT_CONFIG, ATTACHMENT_SCENARIO
from logs.prediction import NO_DISTURBANCES, SentDisturbances
from logs.reader import Run


def sent_disturbances(run: Run) -> SentDisturbances:
    """The scenario's impulse disturbances, when the run's config sent them (``[simulator] disturbances``).

    Without the ``scenario.toml`` or ``config.toml`` attachment none is
    predicted (and nothing said); with one that does not parse, none, and the
    note says why.
    """
    scenario_att = run.attachments.get(ATTACHMENT_SCENARIO)
    config_att = run.attachments.get(ATTACHMENT_CONFIG)
    if scenario_att is None or config_att is None:
        return NO_DISTURBANCES
    try:
        scenario = parse_scenario_toml(scenario_att.data.decode("utf-8"), source=f"{run.path}:{ATTACHMENT_SCENARIO}")
        config = parse_config_toml(
            config_att.data.decode("utf-8"), source=f"{run.path}:{ATTACHMENT_CONFIG}", legacy=True
        )
    except (AutopilotError, UnicodeDecodeError) as exc:
        return SentDisturbances(note=f"; no disturbances predicted (scenario or config attachment not usable: {exc})")
    if not scenario.disturbances:
        return NO_DISTURBANCES
    if not config.simulator.disturbances:
        return SentDisturbances(note="; the scenario's disturbances were not sent (sim_disturbances off)")
    return SentDisturbances(impulses=tuple((d.at_s, tuple(d.e0)) for d in scenario.disturbances))
