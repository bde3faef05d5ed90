#!/usr/bin/env bash
# Record sitl_mavproxy.tlog: ArduPlane SITL -> MAVProxy (logging, 4 Hz streams) -> fly_sitl.py.
# Run from the repository root: tests/data/foreign/make_sitl_tlog.sh OUT.tlog  (the SITL's README: run-sitl only)
set -eu
out=$(realpath "$1")
here=$(cd "$(dirname "$0")" && pwd)
py=${PYTHON:-/work/venv/bin/python}
mavproxy=${MAVPROXY:-/work/venv/bin/mavproxy.py}
sitl=${RUN_SITL:-/work/shared/peers/arduplane/run-sitl}
"$sitl" -- bash -c "
  state=\$(mktemp -d)
  '$mavproxy' --master=\$SITL_GCS_URL --out=udpout:127.0.0.1:14570 --streamrate=4 --logfile '$out' \
    --state-basedir \$state --daemon --non-interactive >\$state/mavproxy.out 2>&1 & mp=\$!
  '$py' '$here/fly_sitl.py' udpin:127.0.0.1:14570
  kill \$mp; wait \$mp 2>/dev/null; rm -rf \$state"
