#!/usr/bin/env bash
# Checks the README's multi-machine commands on this machine before a cluster run: a tiny
# configuration through GNU parallel (scripts/cluster/parallel.sh) and through a single-node
# Slurm (scripts/cluster/*.sbatch, submitted by scripts/cluster/submit.sh), each compared with
# one unsharded run of the same configuration; plus what a cluster does to tasks (a task killed
# and resumed, a duplicate task, a missing shared folder). Installs nothing.
#
#   scripts/cluster-smoke.sh [parallel|slurm|both]   (default both; Slurm needs root)
#
# The README shows the files under scripts/cluster/ verbatim (a test checks it), so what this
# script runs is what a user copies.
set -euo pipefail
cd "$(dirname "$0")/.."
engines=${1:-both}
case "$engines" in parallel|slurm|both) ;; *) echo "usage: $0 [parallel|slurm|both]" >&2; exit 2;; esac

need() {
    command -v "$1" >/dev/null || {
        echo "error: \`$1\` not found. $2" >&2
        exit 3
    }
}
if [ "$engines" != slurm ]; then
    need parallel "Debian/Ubuntu: apt-get install parallel"
fi
if [ "$engines" != parallel ]; then
    for c in slurmctld slurmd sbatch squeue scontrol sinfo munged; do
        need "$c" "Debian/Ubuntu: apt-get install slurm-wlm munge"
    done
    [ "$(id -u)" = 0 ] || { echo "error: the single-node Slurm needs root (it starts slurmctld, slurmd and munged)" >&2; exit 3; }
fi

echo "building the experiments binary"
cargo build --release -q -p experiments
export EXP=$PWD/target/release/experiments PRESET=quick
WORK=$(mktemp -d /tmp/cluster-smoke.XXXXXX)
# A tiny configuration: 3 iterations per method, every model deployed on a small track.
cat > "$WORK/tiny.json" <<'JSON'
{"explore": {"iterations": 3, "samples": 48, "episode_seconds": 5, "coverage_iterations": [1, 3],
             "field": {"size": 16.0, "mu": 0.7, "map_cell": 0.5, "margin": 1.0, "ramp": 0.0}},
 "deploy": {"samples": 48, "every": 1, "bin_iterations": 2, "showcase_laps": 1, "time_limit_factor": 1.0,
            "track": {"scale": 0.25, "width": 8.0, "margin": 0.9, "map_cell": 0.25}},
 "train": {"epochs": 3}}
JSON
export CONFIG="--config $WORK/tiny.json"

# Every data file equal (not the timings, locks, figures or the report's prose).
same() {
    diff -r --exclude='timing*' --exclude='.*' --exclude=figures --exclude=REPORT.md "$1" "$2" >/dev/null || {
        echo "FAIL: $2 differs from the unsharded run $1:" >&2
        diff -rq --exclude='timing*' --exclude='.*' --exclude=figures --exclude=REPORT.md "$1" "$2" | head >&2
        exit 1
    }
}

t0=$(date +%s)
echo "unsharded reference run"
REF=$WORK/reference
"$EXP" explore --preset quick $CONFIG --out "$REF" --quiet
"$EXP" deploy --preset quick $CONFIG --out "$REF" --quiet
"$EXP" report --out "$REF" >/dev/null
echo "  $(( $(date +%s) - t0 )) s"

if [ "$engines" != slurm ]; then
    t0=$(date +%s)
    echo "GNU parallel: a task killed mid-run, then scripts/cluster/parallel.sh with a duplicate task"
    export OUT=$WORK/parallel/run
    mkdir -p "$WORK/parallel"
    # Killed (as at a time limit) after a few seconds; the parallel run resumes it.
    timeout -s KILL 4 "$EXP" explore --preset quick $CONFIG --out "$OUT" --quiet --shard 0/2 || true
    # A duplicate of shard 1 beside the parallel run: it waits for the lock and finds nothing to do.
    "$EXP" explore --preset quick $CONFIG --out "$OUT" --quiet --resume --wait --shard 1/2 &
    dup=$!
    bash scripts/cluster/parallel.sh >/dev/null
    wait "$dup"
    same "$REF" "$OUT"
    echo "  ok: equal to the unsharded run ($(( $(date +%s) - t0 )) s)"
    # A missing shared folder is an error, not a local folder created in its place.
    if OUT=$WORK/not-mounted/run SLURM_ARRAY_TASK_ID=0 SLURM_ARRAY_TASK_COUNT=1 \
        bash scripts/cluster/explore.sbatch 2>"$WORK/missing.err"; then
        echo "FAIL: a missing shared folder was not refused" >&2
        exit 1
    fi
    grep -q "shared folder $WORK/not-mounted is missing" "$WORK/missing.err"
    [ ! -e "$WORK/not-mounted" ]
    echo "  ok: a missing shared folder is refused: $(cat "$WORK/missing.err")"
fi

if [ "$engines" != parallel ]; then
    t0=$(date +%s)
    echo "single-node Slurm: slurmctld + slurmd (+ munged) with a configuration in $WORK/slurm"
    S=$WORK/slurm
    mkdir -p "$S/state" "$S/spool"
    node=$(hostname -s)
    cat > "$S/slurm.conf" <<CONF
ClusterName=smoke
SlurmctldHost=$node
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MpiDefault=none
StateSaveLocation=$S/state
SlurmdSpoolDir=$S/spool
SlurmctldPidFile=$S/slurmctld.pid
SlurmdPidFile=$S/slurmd.pid
SlurmctldLogFile=$S/slurmctld.log
SlurmdLogFile=$S/slurmd.log
NodeName=$node CPUs=$(nproc) State=UNKNOWN
PartitionName=smoke Nodes=$node Default=YES MaxTime=INFINITE State=UP
CONF
    export SLURM_CONF=$S/slurm.conf
    started_munge=
    if ! pgrep -x munged >/dev/null; then
        mkdir -p /run/munge
        munged --force
        started_munge=1
    fi
    slurmctld -f "$SLURM_CONF"
    slurmd -f "$SLURM_CONF"
    stop() {
        scontrol shutdown >/dev/null 2>&1 || true
        sleep 1
        pkill -f "slurmd -f $SLURM_CONF" 2>/dev/null || true
        pkill -f "slurmctld -f $SLURM_CONF" 2>/dev/null || true
        if [ -n "$started_munge" ]; then pkill -x munged || true; fi
    }
    trap stop EXIT
    for _ in $(seq 60); do
        sinfo --noheader -o %T 2>/dev/null | grep -q idle && break
        sleep 1
    done
    sinfo --noheader -o %T | grep -q idle || { echo "FAIL: the Slurm node did not come up; see $S/*.log" >&2; exit 1; }
    export OUT=$WORK/slurm-run/run
    mkdir -p "$WORK/slurm-run"
    cd "$WORK/slurm-run"
    ln -s "$OLDPWD/scripts" scripts
    bash scripts/cluster/submit.sh >/dev/null &
    submitted=$!
    # Requeue the first explore task that runs, as a preemption or a node failure would: Slurm
    # kills it and starts it again, and it resumes.
    requeued=
    for _ in $(seq 100); do
        task=$(squeue --noheader -t R -n penn-explore -o %i 2>/dev/null | head -1)
        if [ -n "$task" ]; then
            sleep 1
            scontrol requeue "$task" && requeued=$task
            break
        fi
        sleep 0.2
    done
    wait "$submitted"
    cd "$OLDPWD"
    if [ -n "$requeued" ]; then
        echo "  requeued task $requeued while it ran"
    else
        echo "  (no explore task was seen running to requeue)"
    fi
    for f in "$WORK"/slurm-run/slurm-*.out; do
        if grep -q error "$f"; then echo "FAIL: $f:" >&2; cat "$f" >&2; exit 1; fi
    done
    same "$REF" "$OUT"
    echo "  ok: the job arrays' results equal the unsharded run ($(( $(date +%s) - t0 )) s)"
fi
echo "cluster smoke test passed (work in $WORK)"
