#!/usr/bin/env bash
# Distributed optimisation (MPI): strong scaling of `pbdr optimize` with 1, 2
# and 4 local processes, and the share of the all-reduce, on the cloud demo's
# 8 views at 64x64 with the density grid at 64^3, 128^3 and 256^3 voxels.
# Writes bench/results/mpi.csv and mpi.txt; see bench/README.md, section
# "Distributed optimisation (MPI)", for the method, the numbers and the
# projection to 64 nodes.
#
#   bench/mpi.sh [--quick]
#
# --quick: 64^3 and 128^3 only, 4 timed iterations instead of 8.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"

grids=(64 128 256)
iters=9          # the first (upsampling from 16^3, first majorants) is not timed
case "${1:-}" in
    --quick) grids=(64 128); iters=5 ;;
    "") ;;
    *) echo "usage: bench/mpi.sh [--quick]" >&2; exit 2 ;;
esac

ninja -C build >/dev/null
pbdr=$root/build/cli/pbdr
if ! "$pbdr" optimize --help | grep -q "This build: with MPI"; then
    echo "bench/mpi.sh: build/ has no MPI (scripts/bootstrap configures it with -Dmpi=enabled)" >&2
    exit 1
fi
mpirun=(mpirun --oversubscribe --bind-to none)
[ "$(id -u)" -ne 0 ] || mpirun+=(--allow-run-as-root)

out=bench/results/mpi
mkdir -p "$out"
csv=bench/results/mpi.csv
log=bench/results/mpi.txt
: >"$log"
echo "grid,processes,threads,iterations,seconds_per_iteration,allreduce_seconds,wait_seconds,update_seconds,run_seconds,gradient_mb,commit" >"$csv"
commit=$(git rev-parse --short HEAD 2>/dev/null || echo unknown)
cores=$(nproc)
echo "machine: $cores cores, $(uname -sr); load average $(cut -d' ' -f1-3 /proc/loadavg)" | tee -a "$log"

data=$root/$out/data
build/demos/demo-cloud-gen "$data" >/dev/null
scene=(demos/cloud/optimize.xml -D data="$data" -D res=64 --param cloud.sigma_t.data --spp 4 --seed 3 --lr 0.05
       --checkpoint-every 0 --target-spp 4)

# The targets once, shared by every run.
"$pbdr" optimize "${scene[@]}" --target-scene demos/cloud/reference.xml --iters 0 -o "$out/targets" >/dev/null

# One run: processes, threads per process, grid side.
run() {
    local np=$1 threads=$2 res=$3 dir=$out/run-$1x$2-$3
    rm -rf "$dir"
    "${mpirun[@]}" -n "$np" "$pbdr" optimize "${scene[@]}" --targets "$out/targets" --iters "$iters" \
        --upsample "0:$res" --threads "$threads" -o "$dir" >"$dir.log" 2>&1 ||
        { cat "$dir.log" >&2; exit 1; }
    # Seconds per iteration from progress.csv, without iteration 0.
    local per
    per=$(awk -F, -v n="$iters" 'NR == 2 { a = $3 } NR == n + 1 { b = $3 } END { printf "%.4f", (b - a) / (n - 1) }' \
          "$dir/progress.csv")
    # "distributed: ... of R s in the iterations: all-reduce S s, waiting W s, updates U s" (P > 1 only).
    local line sum=0 wait=0 upd=0 total=0
    line=$(grep '^distributed:' "$dir.log" || true)
    if [ -n "$line" ]; then
        total=$(sed -E 's/.* of ([0-9.]+) s in the iterations.*/\1/' <<<"$line")
        sum=$(sed -E 's/.*all-reduce ([0-9.]+) s.*/\1/' <<<"$line")
        wait=$(sed -E 's/.*slowest ([0-9.]+) s.*/\1/' <<<"$line")
        upd=$(sed -E 's/.*every process ([0-9.]+) s.*/\1/' <<<"$line")
    fi
    local mb
    mb=$(awk -v r="$res" 'BEGIN { printf "%.1f", r * r * r * 4 / 1048576 }')
    echo "$res,$np,$threads,$iters,$per,$sum,$wait,$upd,$total,$mb,$commit" >>"$csv"
    printf "%4d^3  %d process(es) x %d thread(s): %.3f s/iteration" "$res" "$np" "$threads" "$per" | tee -a "$log"
    if [ -n "$line" ]; then
        awk -v s="$sum" -v w="$wait" -v u="$upd" -v t="$total" \
            'BEGIN { printf "; all-reduce %.1f %%, waiting %.1f %%, updates %.1f %% of %.2f s\n", 100 * s / t, 100 * w / t, 100 * u / t, t }' |
            tee -a "$log"
    else
        echo | tee -a "$log"
    fi
}

for res in "${grids[@]}"; do
    run 1 "$cores" "$res"   # one process using the machine: the baseline
    run 1 1 "$res"
    run 2 1 "$res"
    run 4 1 "$res"
done
echo "wrote $csv and $log"
