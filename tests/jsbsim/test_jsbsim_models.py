"""Loading JSBSim models: no socket and no output file, ever; clear refusals.

The 737 declares two ``<input port=...>`` directives (TCP servers on 0.0.0.0,
ports 5137 and 5139); global5000 and B17 declare CSV ``<output>`` files. Each
is loaded and flown a few steps, and the test checks that this process holds
no new socket (``/proc/self/fd``), that nothing listens on the 737's ports
(``/proc/net/tcp*``), and that no output file appeared in the working
directory. A control shows the check would catch it: the unstripped 737,
loaded inside a private network namespace (``unshare -rn``, so 0.0.0.0 there
is nobody's network), does open sockets.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("jsbsim")

from hil.jsbsim.errors import ModelNotFoundError, SocketDirectiveError
from hil.jsbsim.models import MessageLog, find_directives, find_model, open_fdm, prepared_model

from .conftest import socket_inodes

PORTS_737 = (5137, 5139)


def _listening_ports() -> set[int]:
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6", "/proc/net/udp", "/proc/net/udp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local = line.split()[1]
            ports.add(int(local.rsplit(":", 1)[1], 16))
    return ports


@pytest.mark.parametrize("model, tag", [("737", "input"), ("global5000", "output"), ("B17", "output")])
def test_a_model_with_directives_opens_no_socket_and_writes_no_file(model, tag, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert any(d.tag == tag for d in find_directives(find_model(model).folder)), "the shipped model declares them"
    before_sockets, before_ports = socket_inodes(), _listening_ports()
    with prepared_model(model) as prepared:
        assert [d.tag for d in prepared.stripped].count(tag) >= 1
        assert find_directives(prepared.root / "aircraft" / model) == []
        fdm = open_fdm(prepared, MessageLog())
        fdm.run_ic()
        for _ in range(20):
            fdm.run()
        assert socket_inodes() - before_sockets == set()
        assert not (set(PORTS_737) & (_listening_ports() - before_ports))
        del fdm
    assert list(tmp_path.iterdir()) == [], "no output file written in the working directory"


def test_the_private_root_is_removed_afterwards():
    with prepared_model("737") as prepared:
        root = prepared.root
        assert (root / "aircraft" / "737" / "737.xml").is_file()
    assert not root.exists()


def test_refusing_directives_names_them():
    with pytest.raises(SocketDirectiveError) as info, prepared_model("737", strip_directives=False):
        pass
    message = str(info.value)
    assert "'737'" in message and 'port="5137"' in message and 'port="5139"' in message and "refused" in message


@pytest.mark.skipif(shutil.which("unshare") is None, reason="needs unshare for a private network namespace")
def test_control_the_unstripped_737_does_open_sockets_in_a_private_namespace():
    probe = textwrap.dedent(
        """
        import os, jsbsim
        jsbsim.set_logger(jsbsim.DefaultLogger(jsbsim.LogLevel.FATAL))
        fdm = jsbsim.FGFDMExec(None)
        fdm.load_model("737")
        fdm.run_ic()
        fdm.run()
        socks = 0
        for f in os.listdir("/proc/self/fd"):
            try:
                socks += os.readlink(f"/proc/self/fd/{f}").startswith("socket:")
            except OSError:
                pass
        print(socks)
        """
    )
    try:
        result = subprocess.run(
            ["unshare", "-rn", sys.executable, "-c", probe], capture_output=True, text=True, timeout=120
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"cannot run in a private network namespace: {exc}")
    if result.returncode != 0 and "unshare" in result.stderr:
        pytest.skip(f"no private network namespace here: {result.stderr.strip()}")
    assert result.returncode == 0, result.stderr
    assert int(result.stdout.strip().splitlines()[-1]) >= 1


def test_missing_model_name_is_refused_with_close_names():
    with pytest.raises(ModelNotFoundError) as info:
        find_model("c172")
    message = str(info.value)
    assert "no JSBSim model named 'c172'" in message and "c172p" in message and "did you mean" in message


@pytest.mark.parametrize(
    "given, expected",
    [
        ("", "no JSBSim model named"),
        ("/nonexistent/folder/x1", "does not exist"),
    ],
)
def test_empty_or_missing_path_is_refused(given, expected):
    with pytest.raises(ModelNotFoundError, match=expected):
        find_model(given)


def test_a_folder_without_its_model_file_is_refused(tmp_path):
    (tmp_path / "mine").mkdir()
    with pytest.raises(ModelNotFoundError, match=r"has no mine\.xml"):
        find_model(str(tmp_path / "mine"))
