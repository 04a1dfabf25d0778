# GNU parallel (one machine, or add --sshlogin hosts with a shared $OUT): explore over 2 shards,
# deploy over 3, then report. $EXP is the experiments binary, $OUT the shared results folder,
# $PRESET the preset, $CONFIG optional extra arguments (e.g. --config overrides.json).
parallel -j2 --halt now,fail=1 "$EXP" explore --preset "$PRESET" $CONFIG --out "$OUT" --quiet --resume --wait --shard {}/2 ::: 0 1
parallel -j3 --halt now,fail=1 "$EXP" deploy --preset "$PRESET" $CONFIG --out "$OUT" --quiet --resume --wait --shard {}/3 ::: 0 1 2
"$EXP" report --out "$OUT"
