"""``autopilot linearize`` end to end: report, aircraft file the design accepts, header, refusals, no jsbsim.

Also measures the command's wall time including validation (the issue's goal:
under 5 s), printed with ``-s``; not asserted, as this host is shared.
"""

from __future__ import annotations

import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from autopilot.cli import main
from hil.jsbsim.aircraft_toml import uncommented

from .conftest import HAVE_JSBSIM

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_JSBSIM, reason="jsbsim is not installed")
def test_linearize_writes_a_file_that_design_accepts(tmp_path, capsys):
    out = tmp_path / "c172p.toml"
    start = time.perf_counter()
    status = main(["linearize", "--jsbsim", "c172p", "--airspeed", "100kt", "--altitude", "4000ft", "--out", str(out)])
    wall_s = time.perf_counter() - start
    report = capsys.readouterr().out
    print(report, f"\nlinearize wall time {wall_s:.2f} s", file=sys.stderr)
    assert status == 0
    for expected in (
        "Trim (FGTrim full), straight and level at 100 KCAS",
        "residual accelerations",
        "short period:",
        "phugoid:",
        "actuator throttle: first-order lag",
        "elevator doublet",
        "throttle step",
        "Starter design choices",
    ):
        assert expected in report
    text = out.read_text()
    assert text.startswith(
        "# Made by: autopilot linearize --jsbsim c172p --airspeed 100kt --altitude 4000ft --airspeed-kind indicated"
    )
    data = tomllib.loads(text)
    provenance = tomllib.loads(uncommented(text, "[jsbsim]"))["jsbsim"]
    assert provenance["model"] == "c172p" and provenance["airspeed_kind"] == "indicated"
    assert data["simulator"]["fdm"] == "jsbsim" and data["simulator"]["jsbsim"]["airspeed_kind"] == "indicated"
    assert data["outputs"][0]["trim"] == pytest.approx(51.4444, rel=1e-4)
    assert tomllib.loads(uncommented(text, "[actuators.elevator]"))["actuators"]["throttle"]["kind"] == "first_order"
    assert main(["design", str(out)]) == 0
    design_report = capsys.readouterr().out
    assert "stable: True" in design_report
    assert (
        main(["linearize", "--jsbsim", "c172p", "--airspeed", "100kt", "--altitude", "4000ft", "--out", str(out)]) == 2
    )
    assert "exists; use --force" in capsys.readouterr().err


@pytest.mark.skipif(not HAVE_JSBSIM, reason="jsbsim is not installed")
@pytest.mark.parametrize(
    "argv, message",
    [
        (["--jsbsim", "c172", "--airspeed", "100kt", "--altitude", "4000ft"], "no JSBSim model named 'c172'"),
        (["--jsbsim", "c172p", "--airspeed", "45kt", "--altitude", "4000ft"], "outside its level-flight envelope"),
        (["--jsbsim", "c172p", "--airspeed", "100", "--altitude", "4000ft"], "write a number with a unit"),
        (
            ["--jsbsim", "737", "--airspeed", "250kt", "--altitude", "20000ft", "--refuse-directives"],
            "declares input/output directives",
        ),
    ],
)
def test_refusals_are_one_clear_error_line(argv, message, capsys):
    assert main(["linearize", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("Error: ") and message in err


def test_without_jsbsim_the_command_says_how_to_install_it(tmp_path):
    probe = (
        "import sys; sys.modules['jsbsim'] = None\n"
        "from autopilot.cli import main\n"
        "sys.exit(main(['linearize', '--jsbsim', 'c172p', '--airspeed', '100kt', '--altitude', '4000ft']))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", probe],
        capture_output=True,
        text=True,
        cwd=REPO,
        env={"PYTHONPATH": str(REPO), "XDG_CONFIG_HOME": str(tmp_path), "PATH": "/usr/bin:/bin"},
        timeout=120,
    )
    assert result.returncode == 2, result.stderr
    assert (
        "Error: the jsbsim package is not installed" in result.stderr and "pip install -e '.[jsbsim]'" in result.stderr
    )


SHIPPED_JSBSIM = ("c172p", "737")


@pytest.mark.parametrize("name", SHIPPED_JSBSIM)
def test_shipped_jsbsim_aircraft_files_design_and_state_what_made_them(name, capsys):
    from design.aircraft_file import builtin_aircraft_path

    path = builtin_aircraft_path(name)
    text = path.read_text()
    assert text.startswith(f"# Made by: autopilot linearize --jsbsim {name} ")
    provenance = tomllib.loads(uncommented(text, "[jsbsim]"))["jsbsim"]
    assert provenance["model"] == name and provenance["jsbsim_version"].startswith("1.3.")
    assert all(v["rms_error_pct_of_peak"][k] <= 10.0 for v in provenance["validation"] for k in ("airspeed", "pitch"))
    assert tomllib.loads(text)["simulator"]["jsbsim"]["model"] == name
    assert main(["design", str(path)]) == 0
    assert "stable: True" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_JSBSIM, reason="jsbsim is not installed")
def test_the_shipped_c172p_file_is_what_its_header_command_makes(tmp_path, capsys):
    import numpy as np

    from design.aircraft_file import builtin_aircraft_path, read_aircraft_file

    shipped = read_aircraft_file(builtin_aircraft_path("c172p"))
    out = tmp_path / "again.toml"
    assert (
        main(["linearize", "--jsbsim", "c172p", "--airspeed", "100kt", "--altitude", "4000ft", "--out", str(out)]) == 0
    )
    again = read_aircraft_file(out)
    np.testing.assert_allclose(again.F, shipped.F, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(again.G, shipped.G, rtol=1e-6, atol=1e-9)
    assert [c.k for c in again.channels] == pytest.approx([c.k for c in shipped.channels], rel=1e-6)
