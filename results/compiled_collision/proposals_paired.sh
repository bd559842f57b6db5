cd /work/wt/compiled; export PYTHONPATH=$PWD; V=/work/main/.venv/bin
rm -rf /tmp/cc/pair_coal /tmp/cc/pair_compiled
cat /proc/loadavg
for round in 1 2 3; do
  for b in coal compiled; do
    t0=$(date +%s.%N)
    nice -n 10 $V/pls dataset proposals --out /tmp/cc/pair_$b --requests $((round*2)) --shard-size 2 --max-shards 1 --seed 77 --config /tmp/cc/cfg_$b.yaml > /dev/null 2>>/tmp/cc/paired.err
    t1=$(date +%s.%N)
    echo "round $round $b wall $(echo "$t1 - $t0" | bc)"
  done
done
cat /proc/loadavg
