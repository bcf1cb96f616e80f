#!/bin/bash
# How the daemon answers the robot's cycles, seen from outside it, over a few minutes:
# the daemon (robot clock), sim-driver (an RSI-style driver that counts, per cycle, the
# set-points answering its joint state, and times them) and sim-mocap replaying the bundled
# recording back to back. Writes OUT/driver.json and OUT/daemon.json.
#
#   launch/measure-cycles.sh [SECONDS=180] [OUT=out/measure-cycles] [ROBCAP=target/release/robcap]
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-180}
out=${2:-out/measure-cycles}
bin=${3:-target/release/robcap}
mkdir -p "$out"
prefix=robcap-measure-$$
"$bin" daemon --services "$prefix" --enable --summary "$out/daemon.json" 2> "$out/daemon.log" &
daemon=$!
"$bin" sim-driver --services "$prefix" --summary "$out/driver.json" 2> "$out/driver.log" &
driver=$!
end=$((SECONDS + secs))
runs=0
while [ $SECONDS -lt $end ]; do
  "$bin" sim-mocap --services "$prefix" --trajectory data/Vicon.c3d --marker Daphnee:WRIST 2> "$out/mocap.log"
  runs=$((runs + 1))
done
kill -INT $daemon; wait $daemon
kill -INT $driver; wait $driver
echo "recording replayed $runs times; driver's view:"
cat "$out/driver.json"
