"""The bridge's law is design.law.ControlLaw (its tests: tests/design/test_design_law.py); refusals are ConfigError."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.errors import ConfigError
from autopilot.law import ControlLaw
from design.law import ControlLaw as DesignLaw


def test_the_bridge_runs_the_design_law_and_its_refusal_is_a_config_error() -> None:
    # A = 1 integrator with D = diag(0.1, 1): A - B D^-1 C = 1 - 10 = -9, spectral radius 9.
    assert issubclass(ControlLaw, DesignLaw)
    with pytest.raises(ConfigError, match="spectral radius"):
        ControlLaw(
            A=np.array([[1.0]]),
            B=np.array([[1.0, 0.0]]),
            C=np.array([[1.0], [0.0]]),
            D=np.array([[0.1, 0.0], [0.0, 1.0]]),
            dt_s=0.02,
            input_per_model_unit=[1.0, 1.0],
            output_trim=[0.0, 0.0],
            output_per_model_unit=[1.0, 1.0],
            output_min=[-1.0, -1.0],
            output_max=[1.0, 1.0],
            output_rate_limit_per_s=[None, None],
        )
