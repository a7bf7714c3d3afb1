#!/usr/bin/env bash
# Regenerates every figure of docs/results.md (PNG in docs/figures/) and
# prints the numbers quoted there. Takes about a minute on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --no-default-features --quiet
C=./target/release/chorus
F=docs/figures
mkdir -p "$F"
run() { echo; echo "\$ chorus $*"; "$C" "$@"; }

# a. The paper's figure, and the contraction rate for N = 8.
run swarm --scenario scenarios/paper-figure.ron --plot "$F/a-paper.png"
run swarm --robots 8 --duration 10 --plot "$F/a-n8.png"
for k in 0.5 2; do run swarm --robots 8 --duration 10 --kappa "$k"; done

# b. Latency sweep: 8 robots, T = 2 s, κ = 1, jitter half the latency, 5 % loss.
run sweep --robots 8 --period 2 --kappa 1 --duration 60 --loss 0.05 --stale 5 \
    --latencies 0..2000/100 --no-clock-sync --plot "$F/b-latency.png"
# What breaks what: constant delay against jitter.
run swarm --robots 8 --duration 60 --latency 1000 --stale 5 --prediction rotation
run swarm --robots 8 --duration 60 --latency 1000 --jitter 25 --stale 5 --prediction rotation
run swarm --robots 8 --duration 60 --latency 300 --stale 5 --prediction linear
run swarm --robots 8 --duration 60 --latency 100 --stale 5 --prediction none

# c. NTP start against the quorum: a late start, a fall, a 0.5 % rate error.
run swarm --scenario scenarios/late-fallen-drifting.ron --ntp-start --plot "$F/c-ntp.png"
run swarm --scenario scenarios/late-fallen-drifting.ron --plot "$F/c-quorum.png"

# d. A 10 s server outage.
run swarm --robots 8 --duration 40 --clock-rate-error 0.5 --outage 15..25 --csv "$F/d-outage.csv" --plot "$F/d-outage.png"

# e. Clock offsets: the floor set by clock sync.
for ms in 1 10 50; do run swarm --robots 8 --duration 30 --clock-offset "$ms" --plot "$F/e-offset-$ms.png"; done

# f. Scale with the stable integrator (wall-clock in the bench: cargo bench --bench swarm).
for n in 10 100 1000 10000; do
    d=60; [ "$n" -ge 10000 ] && d=10
    start=$(date +%s.%N)
    run swarm --robots "$n" --duration "$d" --integrator stable
    end=$(date +%s.%N)
    echo "wall: $(echo "($end - $start) / $d" | bc -l | cut -c1-6) s per simulated second"
done
