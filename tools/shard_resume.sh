#!/bin/bash
# A folder split into N shards run concurrently, killed part way (half the shards by SIGTERM,
# half by SIGKILL), then resumed with --skip-existing; checks that every input has exactly one
# whole map, that no map was written twice and that no temporary file is left.
#
#   tools/shard_resume.sh IMAGES OUT [SHARDS] [KILL_AFTER_S] [DME]
#   e.g. dme synth --out /tmp/b1000 --count 1000 --size 64 --seed 3
#        tools/shard_resume.sh /tmp/b1000/images /tmp/b1000-out 4 20
set -u
images=$1 out=$2 shards=${3:-4} kill_after=${4:-20} dme=${5:-dme}
logs=$out.logs
rm -rf "$out" "$logs" && mkdir -p "$out" "$logs"
inputs=$(find "$images" -type f | wc -l)
now() { date +%s.%N; }
elapsed() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }'; }

pids=()
run_all() { # phase, extra flags...: starts the shards, their ids in pids
    local phase=$1
    shift
    pids=()
    for i in $(seq 1 "$shards"); do
        "$dme" estimate "$images" -o "$out" --method ml --shard "$i/$shards" "$@" \
            >/dev/null 2>"$logs/$phase-$i.log" &
        pids+=($!)
    done
}

start=$(now)
run_all run
sleep "$kill_after"
for k in "${!pids[@]}"; do
    if ((k % 2 == 0)); then sig=TERM; else sig=KILL; fi
    kill -s $sig "${pids[$k]}" 2>/dev/null
    echo "shard $((k + 1)): SIG$sig"
done
for k in "${!pids[@]}"; do
    wait "${pids[$k]}"
    echo "shard $((k + 1)) exit $?"
done
maps=$(find "$out" -type f ! -name '.dme-*' | wc -l)
parts=$(find "$out" -name '.dme-*' | wc -l)
echo "killed after $(elapsed "$start") s: $maps of $inputs maps, $parts temporary files"

start=$(now)
run_all resume --skip-existing
for k in "${!pids[@]}"; do
    wait "${pids[$k]}"
    echo "resumed shard $((k + 1)) exit $?: $(tail -n 1 "$logs/resume-$((k + 1)).log")"
done
echo "resume took $(elapsed "$start") s"

maps=$(find "$out" -type f ! -name '.dme-*' | wc -l)
parts=$(find "$out" -name '.dme-*' | wc -l)
twice=$(cat "$logs"/*.log | grep ' → ' | sed 's/.* → //' | sort | uniq -d | wc -l)
written=$(cat "$logs"/*.log | grep -c ' → ')
bad=0
for f in "$out"/*; do
    "$dme" info "$f" >/dev/null 2>&1 || { echo "unreadable: $f"; bad=$((bad + 1)); }
done
echo "after resume: $maps of $inputs maps, $parts temporary files, $written writes logged," \
    "$twice maps written twice, $bad unreadable"
[ "$maps" -eq "$inputs" ] && [ "$parts" -eq 0 ] && [ "$twice" -eq 0 ] && [ "$bad" -eq 0 ]
