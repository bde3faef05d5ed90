#!/usr/bin/env bash
# Record sim_mavproxy.tlog: our simulator <- MAVProxy (logging) -> autopilot fly, 20 s, on 127.0.0.1.
# Run from the repository root: tests/data/foreign/make_sim_tlog.sh OUT.tlog
set -eu
out=$1
py=${PYTHON:-/work/venv/bin/python}
mavproxy=${MAVPROXY:-/work/venv/bin/mavproxy.py}
state=$(mktemp -d)
sim= mp=
trap 'kill $mp $sim 2>/dev/null; rm -rf "$state"' EXIT
# the simulated vehicle as `autopilot sim --listen udp:127.0.0.1:14601 --turbulence off --no-noise` runs it
PYTHONPATH=. "$py" -c 'from hil.sim import SimConfig, Simulator
with Simulator(SimConfig(listen_port=14601, turbulence="off", sensor_noise=False)) as s: s.run(lambda: False)' & sim=$!
sleep 2
"$mavproxy" --master=udpout:127.0.0.1:14601 --out=udpout:127.0.0.1:14602 --streamrate=-1 \
  --logfile "$out" --state-basedir "$state" --daemon --non-interactive >"$state/mavproxy.out" 2>&1 & mp=$!
sleep 3
PYTHONPATH=. "$py" -m autopilot fly --connect udpin:127.0.0.1:14602 \
  --scenario tests/data/foreign/short_scenario.toml --log none --quiet
