#!/usr/bin/env bash
# Reliability probes: what a new user might do to the `experiments` binary, each with the outcome
# it must have. Bad input must be refused before anything is written, with a one-line message
# naming the key or file; interrupted, damaged or concurrent runs must be repaired, refused or
# waited for; nothing may panic. Runs a release build on tiny configurations (about 2 minutes on
# 2 cores) and prints one line per probe; exits non-zero if any probe fails.
#
#   scripts/probe-reliability.sh            # builds target/release/experiments first
#   EXPERIMENTS=path/to/experiments scripts/probe-reliability.sh
set -uo pipefail
cd "$(dirname "$0")/.."
if [ -z "${EXPERIMENTS:-}" ]; then
  cargo build --release -q -p experiments || exit 1
  EXPERIMENTS=$PWD/target/release/experiments
fi
X=$EXPERIMENTS
W=$(mktemp -d /tmp/probe-reliability.XXXXXX)
trap 'umount "$W/full" "$W/ro" 2>/dev/null; rm -rf "$W"' EXIT
unset RUST_BACKTRACE
start=$(date +%s)
pass=0
fail=0
failed=()

ok() { pass=$((pass + 1)); printf '  ok    %2d %s\n' $((pass + fail)) "$1"; }
bad() { fail=$((fail + 1)); failed+=("$1"); printf '  FAIL  %2d %s\n        %s\n' $((pass + fail)) "$1" "$2"; }

# run NAME: runs the rest of the line, output in $W/out, status in $rc.
run() { "$@" > "$W/out" 2>&1; rc=$?; }

# refused NAME PATTERN CMD…: exit 1 (an error, not a crash), one error line of ≤ 400 bytes
# matching PATTERN, no panic.
refused() {
  local name=$1 pattern=$2
  shift 2
  run "$@"
  local text
  text=$(cat "$W/out")
  if [ $rc -ne 1 ]; then bad "$name" "exit $rc (want 1): ${text:0:300}"
  elif grep -q "panicked" "$W/out"; then bad "$name" "panicked: ${text:0:300}"
  elif ! grep -Eq -- "$pattern" "$W/out"; then bad "$name" "no /$pattern/ in: ${text:0:300}"
  elif [ "$(wc -c < "$W/out")" -gt 400 ]; then bad "$name" "$(wc -c < "$W/out") bytes of error: ${text:0:200}"
  else ok "$name"; fi
}

# succeeds NAME CMD…: exit 0.
succeeds() {
  local name=$1
  shift
  run "$@"
  if [ $rc -eq 0 ]; then ok "$name"; else bad "$name" "exit $rc: $(tail -c 300 "$W/out")"; fi
}

# check NAME CONDITION-COMMAND…: the condition holds.
check() {
  local name=$1
  shift
  if "$@" > "$W/check" 2>&1; then ok "$name"; else bad "$name" "$(tail -c 300 "$W/check")"; fi
}

# cfg FILE JSON: writes a config file.
cfg() { printf '%s\n' "$2" > "$1"; }

# refused_config NAME PATTERN SUBCOMMAND JSON: `SUBCOMMAND --config` of a file holding JSON is
# refused (see `refused`), into a results folder of its own ($W/rN, which must stay unwritten).
configs=0
refused_config() {
  configs=$((configs + 1))
  cfg "$W/c$configs.json" "$4"
  refused "$1" "$2" "$X" "$3" --quiet --config "$W/c$configs.json" --out "$W/r$configs"
}

# The tiny exploration: 3 iterations of 5 s on a 16 m field, K = 48, two methods.
TINY='{"explore": {"iterations": 3, "samples": 48, "episode_seconds": 5, "coverage_iterations": [1, 3],
  "field": {"size": 16.0, "mu": 0.7, "map_cell": 0.5, "margin": 1.0, "ramp": 0.0}},
  "deploy": {"samples": 48, "every": 1, "bin_iterations": 2, "last_model_laps": 2, "time_limit_factor": 1.0,
  "track": {"scale": 0.25, "width": 8.0, "margin": 0.9, "map_cell": 0.25}},
  "train": {"epochs": 3}}'
T=$W/tiny.json
cfg "$T" "$TINY"
# A slower one for interruptions (about 20 s): 6 iterations of up to 10 s on a 100 m field at
# K = 1500.
S=$W/slow.json
sed 's/"iterations": 3, "samples": 48, "episode_seconds": 5/"iterations": 6, "samples": 1500, "episode_seconds": 10/; s/"size": 16.0/"size": 100.0/' "$T" > "$S"
explore() { "$X" explore --quiet --methods Ours,RN --config "$@"; }

echo "probing $X in $W"
echo "configuration refusals (nothing written):"
refused_config "an unknown key is named" 'iteratons' explore '{"explore": {"iteratons": 3}}'
refused_config "an unknown nested key is named" 'sizee' explore '{"explore": {"field": {"sizee": 3}}}'
refused_config "a wrong type is named" 'iterations|invalid type' explore '{"explore": {"iterations": "three"}}'
refused_config "a control period that is no multiple of 10 ms" 'dt' explore '{"controller": {"table": {"dt": 0.105}}, "penn": {"dt": 0.105}}'
refused_config "noise fraction 1e30: its range" '`explore.noise.fraction` = 1e30: must be in \[0, 1\]' explore '{"explore": {"noise": {"kind": "proportional", "fraction": 1e30, "floor": 0.01}}}'
refused_config "explore.samples 1e12 names explore.samples" '`explore.samples` = 1e12' explore '{"explore": {"samples": 1000000000000}}'
refused_config "train.batch_size 1e12 is refused, not aborted" '`train.batch_size` = 1e12' explore '{"train": {"batch_size": 1000000000000}}'
check "the refused run left no folder" test ! -e "$W/r7"
refused_config "explore.iterations 1e12" '`explore.iterations` = 1e12' explore '{"explore": {"iterations": 1000000000000}}'
refused_config "ablate.minutes 1e30" '`ablate.minutes` = 1e30' ablate '{"ablate": {"minutes": 1e30}}'
python3 -c "import json; print(json.dumps({'explore': {'coverage_iterations': list(range(1, 2000001))}}))" > "$W/c10.json"
t0=$(date +%s)
refused "a coverage list of 2 million entries" 'coverage_iterations' "$X" explore --quiet --config "$W/c10.json" --out "$W/r10"
check "… refused within 20 s" test $(($(date +%s) - t0)) -le 20
python3 -c "import json; print(json.dumps({'vehicle': 'v' * 10000000}))" > "$W/c11.json"
refused "a 10 MB vehicle name is echoed cut" '\(10000000 bytes\)' "$X" explore --quiet --config "$W/c11.json" --out "$W/r11"
python3 -c "import json; print(json.dumps({'explore': {'k' * 10000000: 1}}))" > "$W/c12.json"
refused "a 10 MB key is echoed cut" '\(10000000 bytes\)' "$X" explore --quiet --config "$W/c12.json" --out "$W/r12"
python3 -c "import json; print(json.dumps({'preset': 'p' * 10000000}))" > "$W/c13.json"
refused "a 10 MB preset string is refused, cut" 'preset' "$X" explore --quiet --config "$W/c13.json" --out "$W/r13"
refused "an unknown --preset" 'unknown preset `fast`' "$X" explore --quiet --preset fast --out "$W/r14"
refused "an unknown method" 'FOO|method' "$X" explore --quiet --methods Ours,FOO --config "$T" --out "$W/r15"
run "$X" explore --quiet --shard 3/2 --config "$T" --out "$W/r16"
if [ $rc -ne 0 ] && ! grep -q panicked "$W/out" && grep -qi shard "$W/out"; then ok "a shard beyond its count"; else bad "a shard beyond its count" "exit $rc: $(head -c 300 "$W/out")"; fi
refused_config "a seed listed twice" 'seeds' explore '{"seeds": [1, 1]}'
refused_config "no seeds" 'seeds' explore '{"seeds": []}'
refused_config "negative friction" '`deploy.track.mu` = -0.7' deploy '{"deploy": {"track": {"mu": -0.7}}}'
refused_config "1e39 in an f32 field is not finite" 'explore.target_speed' explore '{"explore": {"target_speed": 1e39}}'
refused_config "in range, beyond the memory" 'GiB' explore '{"explore": {"field": {"size": 10000.0, "map_cell": 0.01}}}'
refused_config "in range, beyond the work limit, names the key" 'explore.iterations.*--force' explore '{"explore": {"iterations": 10000, "samples": 100000}}'
refused "a missing config file is named" 'nothere.json' "$X" explore --quiet --config "$W/nothere.json" --out "$W/r23"
printf '{"explore": {"iterations": 3,}}\n' > "$W/c24.json"
refused "a config file that is not JSON is named" 'c24.json' "$X" explore --quiet --config "$W/c24.json" --out "$W/r24"
check "no refused run wrote a folder" bash -c "! ls -d $W/r[0-9]* 2>/dev/null | grep -q ."

echo "runs, damage and repair (tiny runs):"
succeeds "a tiny exploration runs" explore "$T" --out "$W/a"
check "… and its files are there" test -f "$W/a/explore/seed_0/Ours/models/iter_0003.json" -a -f "$W/a/explore/seed_0/RN/progress.json"
cp -r "$W/a" "$W/a0"
succeeds "--resume on a finished run does nothing" explore "$T" --out "$W/a" --resume
check "… and changes no file" diff -r "$W/a0/explore" "$W/a/explore"
sed 's/"samples": 48, "episode/"samples": 40, "episode/' "$T" > "$W/t40.json"
refused "another configuration in the same folder" 'another configuration' "$X" explore --quiet --methods Ours,RN --config "$W/t40.json" --out "$W/a"
mkdir -p "$W/b"
sed '0,/"samples": 48/s//"samples": 40/' "$W/a/config.json" > "$W/b/config.json"
succeeds "a folder holding only a config.json accepts a corrected config" explore "$T" --out "$W/b" --budget 1
rm "$W/a/explore/seed_0/Ours/models/iter_0002.json"
succeeds "a deleted middle model: --resume" explore "$T" --out "$W/a" --resume
check "… rebuilds it byte for byte" cmp "$W/a0/explore/seed_0/Ours/models/iter_0002.json" "$W/a/explore/seed_0/Ours/models/iter_0002.json"
head -c 100 "$W/a0/explore/seed_0/RN/models/iter_0001.json" > "$W/a/explore/seed_0/RN/models/iter_0001.json"
succeeds "a truncated model: --resume" explore "$T" --out "$W/a" --resume
check "… rebuilds it byte for byte" cmp "$W/a0/explore/seed_0/RN/models/iter_0001.json" "$W/a/explore/seed_0/RN/models/iter_0001.json"
head -c 200 "$W/a0/explore/seed_0/Ours/runs/iter_0002.json" > "$W/a/explore/seed_0/Ours/runs/iter_0002.json"
refused "a truncated episode is named" 'iter_0002.json' "$X" report --out "$W/a"
cp "$W/a0/explore/seed_0/Ours/runs/iter_0002.json" "$W/a/explore/seed_0/Ours/runs/"
sed -i '0,/"pair_mean":\[/s//"pair_mean":[1/' "$W/a/explore/seed_0/Ours/models/iter_0003.json"
run "$X" deploy --quiet --methods Ours,RN --config "$T" --out "$W/a"
if [ $rc -ne 0 ] && grep -q "iter_0003.json" "$W/out" && grep -qi "checksum" "$W/out" && ! grep -q panicked "$W/out"; then ok "an edited model fails its checksum, by name"; else bad "an edited model fails its checksum, by name" "exit $rc: $(head -c 300 "$W/out")"; fi
cp "$W/a0/explore/seed_0/Ours/models/iter_0003.json" "$W/a/explore/seed_0/Ours/models/"
rm "$W/a/explore/seed_0/RN/models/iter_0003.json"
refused "deploy without a model names the command that fixes it" 'explore --resume' "$X" deploy --quiet --methods Ours,RN --config "$T" --out "$W/a"
succeeds "… and that command does" explore "$T" --out "$W/a" --resume
check "… to the same bytes" cmp "$W/a0/explore/seed_0/RN/models/iter_0003.json" "$W/a/explore/seed_0/RN/models/iter_0003.json"
cp "$W/a/config.json" "$W/a/config.orig"
sed -i 's/"samples": 48/"samples": 47/' "$W/a/config.json"
refused "a hand-edited config.json is refused by report" 'config|hash' "$X" report --out "$W/a"
mv "$W/a/config.orig" "$W/a/config.json"
succeeds "deploy on the explored folder" "$X" deploy --quiet --methods Ours,RN --config "$T" --out "$W/a"
check "… writes every trial and the last models' laps" test -f "$W/a/deploy/seed_0/RN/iter_0003.json" -a -f "$W/a/deploy/seed_0/Ours/laps.json"
succeeds "report on a part-run folder" "$X" report --out "$W/a"
check "… lists what is missing" grep -q "ablate\|Missing\|missing" "$W/a/REPORT.md"
refused "report on an empty folder" 'config.json' "$X" report --out "$W/empty"

echo "interruption, concurrency, threads, disk:"
succeeds "the slower exploration runs" explore "$S" --out "$W/u"
# interrupted SIGNAL DIR: starts the slower run, signals it after 4 s, checks it was mid-run.
interrupted() {
  # The binary itself in the background (a function would run in a subshell the signal hits).
  "$X" explore --quiet --methods Ours,RN --config "$S" --out "$2" > /dev/null 2>&1 &
  local pid=$!
  sleep 4
  kill "-$1" $pid 2> /dev/null
  wait $pid 2> /dev/null
  check "… the $1 came mid-run" bash -c "! cmp -s $W/u/explore/seed_0/RN/progress.json $2/explore/seed_0/RN/progress.json"
}
interrupted KILL "$W/k"
succeeds "kill -9 mid-run, then --resume" explore "$S" --out "$W/k" --resume
check "… equals the uninterrupted run" diff -r "$W/u/explore" "$W/k/explore"
interrupted TERM "$W/s"
succeeds "SIGTERM mid-run, then --resume" explore "$S" --out "$W/s" --resume
check "… equals the uninterrupted run" diff -r "$W/u/explore" "$W/s/explore"
check "no temp file is left behind" bash -c "! find $W/k $W/s -name '*.tmp*' | grep -q ."
"$X" explore --quiet --methods Ours,RN --config "$S" --out "$W/l" > /dev/null 2>&1 &
pid=$!
sleep 2
refused "a second writer of the same folder is refused" 'being written by another process' "$X" explore --quiet --methods Ours,RN --config "$S" --out "$W/l"
succeeds "… and --wait waits for the first" explore "$S" --out "$W/l" --resume --wait
wait $pid
check "… to the same files" diff -r "$W/u/explore" "$W/l/explore"
succeeds "one thread" env RAYON_NUM_THREADS=1 "$X" explore --quiet --methods Ours,RN --config "$T" --out "$W/t1"
check "… equals two threads" diff -r "$W/a0/explore" "$W/t1/explore"
succeeds "--budget 1 stops after one iteration" explore "$T" --out "$W/g" --budget 1
check "… and --resume finishes it identically" bash -c "$X explore --quiet --methods Ours,RN --config $T --out $W/g --resume > /dev/null 2>&1 && diff -r $W/a0/explore $W/g/explore"
mkdir -p "$W/full" "$W/ro"
if mount -t tmpfs -o size=600k tmpfs "$W/full" 2> /dev/null; then
  run explore "$T" --out "$W/full/r"
  if [ $rc -eq 1 ] && grep -qi "no space\|writing" "$W/out" && ! grep -q panicked "$W/out"; then ok "a full disk is a named write error"; else bad "a full disk is a named write error" "exit $rc: $(head -c 300 "$W/out")"; fi
  check "… that leaves no torn file" bash -c "for f in \$(find $W/full/r -name '*.json'); do python3 -c 'import json,sys; json.load(open(sys.argv[1]))' \$f || exit 1; done"
  umount "$W/full"
else
  bad "a full disk is a named write error" "cannot mount a tmpfs here (needs root)"
fi
if mount -t tmpfs -o size=10m tmpfs "$W/ro" 2> /dev/null && mount -o remount,ro "$W/ro" 2> /dev/null; then
  refused "a read-only results folder is a named error" 'ro|Read-only|read-only' "$X" explore --quiet --methods Ours,RN --config "$T" --out "$W/ro/r"
  umount "$W/ro"
else
  bad "a read-only results folder is a named error" "cannot mount a read-only tmpfs here (needs root)"
fi

echo "interop and listings:"
succeeds "export writes a model as safetensors" "$X" export "$W/a/explore/seed_0/Ours/models/iter_0003.json" --out "$W/m.safetensors"
refused "export of a file that is no model is named" 'config.json' "$X" export "$W/a/config.json" --out "$W/m2.safetensors"
run "$X" ranges
check "ranges lists every key with its range" bash -c "test $rc -eq 0 && grep -q '^| \`explore.noise.fraction\` | \[0, 1\]' $W/out && test \$(grep -c '^| \`' $W/out) -gt 150"

elapsed=$(($(date +%s) - start))
echo "$pass passed, $fail failed in ${elapsed} s"
if [ $fail -gt 0 ]; then
  printf 'failed: %s\n' "${failed[@]}"
  exit 1
fi
