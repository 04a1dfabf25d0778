# Slurm: the explore array, then the deploy array once every explore task has succeeded, then
# report (here: after both arrays have left the queue).
explore=$(sbatch --parsable --export=ALL --array=0-1 scripts/cluster/explore.sbatch)
deploy=$(sbatch --parsable --export=ALL --array=0-2 --dependency=afterok:"$explore" scripts/cluster/deploy.sbatch)
while squeue --noheader --jobs "$explore,$deploy" 2>/dev/null | grep -q .; do sleep 2; done
"$EXP" report --out "$OUT"
