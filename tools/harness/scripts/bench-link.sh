#!/usr/bin/env bash
# The remote MPPI cycle across a real link: the model server in one network namespace, the
# controller's cycle (`pushctl bench mppi --connect`) in another, joined by a veth pair that tc's
# token bucket (tbf) limits to RATE in both directions. Only the namespaces' own addresses
# (10.77.0.1 and 10.77.0.2) are used. The link is set up here and torn down on exit, also when a
# step fails. Needs root and iproute2.
#
#   tools/harness/scripts/bench-link.sh [OUT_DIR]        (RATE=1gbit, SAMPLES=150,512,1024)
#
# Writes OUT_DIR/bench.json and bench.md (default out/bench/mppi-link): the in-process cycle and
# the remote ones over the link, with the bytes of each query and reply.
set -euo pipefail
cd "$(dirname "$0")/../../.."
OUT=${1:-out/bench/mppi-link}
RATE=${RATE:-1gbit}
SAMPLES=${SAMPLES:-150,512,1024}
ROUNDS=${ROUNDS:-3}
PUSHCTL=${PUSHCTL:-$PWD/target/release/pushctl}
SRV=pushlink-srv
CTL=pushlink-ctl
SRV_IP=10.77.0.1
CTL_IP=10.77.0.2
server_pid=

cleanup() {
  if [ -n "$server_pid" ]; then kill "$server_pid" 2>/dev/null || true; wait "$server_pid" 2>/dev/null || true; fi
  ip netns del "$SRV" 2>/dev/null || true
  ip netns del "$CTL" 2>/dev/null || true
}
trap cleanup EXIT
cleanup

[ -x "$PUSHCTL" ] || { echo "no $PUSHCTL: cargo build --release -p pushctl first" >&2; exit 1; }
ip netns add "$SRV"
ip netns add "$CTL"
ip link add pl-srv type veth peer name pl-ctl
ip link set pl-srv netns "$SRV"
ip link set pl-ctl netns "$CTL"
ip -n "$SRV" addr add "$SRV_IP/30" dev pl-srv
ip -n "$CTL" addr add "$CTL_IP/30" dev pl-ctl
for ns in "$SRV" "$CTL"; do ip -n "$ns" link set lo up; done
ip -n "$SRV" link set pl-srv up
ip -n "$CTL" link set pl-ctl up
# A bucket of 32 KB: a reply larger than that goes at RATE, not at the veth's memory speed.
tc -n "$SRV" qdisc add dev pl-srv root tbf rate "$RATE" burst 32kb latency 50ms
tc -n "$CTL" qdisc add dev pl-ctl root tbf rate "$RATE" burst 32kb latency 50ms
tc -n "$SRV" qdisc show dev pl-srv

ip netns exec "$SRV" "$PUSHCTL" model serve --precision f32 --mode peer \
  --listen "tcp/$SRV_IP:7447" --multicast false &
server_pid=$!
ip netns exec "$CTL" "$PUSHCTL" bench mppi --horizons 20 --samples "$SAMPLES" --rounds "$ROUNDS" \
  --connect "tcp/$SRV_IP:7447" --out "$OUT"
tc -n "$SRV" -s qdisc show dev pl-srv
cat "$OUT/bench.md"
