"""Fixtures of the JSBSim tests: one linearization of c172p at 100 KCAS / 4000 ft, shared by the session.

Every test module here starts with ``pytest.importorskip("jsbsim")``, so the
folder is skipped cleanly where the optional dependency is not installed.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import pytest

HAVE_JSBSIM = importlib.util.find_spec("jsbsim") is not None


def socket_inodes() -> set[str]:
    """The socket inodes this process holds open now (``/proc/self/fd``)."""
    found = set()
    for fd in Path("/proc/self/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:"):
            found.add(target)
    return found


@pytest.fixture(scope="session")
def c172p_linearization():
    if not HAVE_JSBSIM:
        pytest.skip("jsbsim is not installed")
    from hil.jsbsim.condition import FlightCondition, parse_airspeed, parse_altitude
    from hil.jsbsim.pipeline import linearize_model

    condition = FlightCondition(parse_airspeed("100kt"), "indicated", parse_altitude("4000ft"))
    return linearize_model("c172p", condition)
