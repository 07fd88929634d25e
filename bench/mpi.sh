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
iters=9          # the first (upsampling from 16^3) is not in seconds_per_iteration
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
echo "grid,processes,threads,iterations,seconds_per_iteration,allreduce_per_iteration,wait_per_iteration,update_per_iteration,compute_per_iteration,cpu_all_per_iteration,gradient_mb,load,commit" >"$csv"
commit=$(git rev-parse --short HEAD 2>/dev/null || echo unknown)
cores=$(nproc)
echo "machine: $cores cores, $(uname -sr); load average $(cut -d' ' -f1-3 /proc/loadavg)" | tee -a "$log"

data=$root/$out/data
build/demos/demo-cloud-gen "$data" >/dev/null
scene=(demos/cloud/optimize.xml -D data="$data" -D res=64 --param cloud.sigma_t.data --spp 4 --seed 3 --lr 0.05
       --checkpoint-every 0 --target-spp 4)

# The targets once, shared by every run.
"$pbdr" optimize "${scene[@]}" --target-scene demos/cloud/reference.xml --iters 0 -o "$out/targets" >/dev/null

# One run: processes, threads per process, grid side. Every run goes through
# mpirun (also with one process), so all pay the same start-up.
run() {
    local np=$1 threads=$2 res=$3 dir=$out/run-$1x$2-$3
    rm -rf "$dir"
    local load
    load=$(cut -d' ' -f1 /proc/loadavg)
    "${mpirun[@]}" -n "$np" "$pbdr" optimize "${scene[@]}" --targets "$out/targets" --iters "$iters" \
        --upsample "0:$res" --threads "$threads" -o "$dir" >"$dir.log" 2>&1 ||
        { cat "$dir.log" >&2; exit 1; }
    # Wall seconds per iteration from progress.csv, without iteration 0 (the upsampling).
    local per
    per=$(awk -F, -v n="$iters" 'NR == 2 { a = $3 } NR == n + 1 { b = $3 } END { printf "%.4f", (b - a) / (n - 1) }' \
          "$dir/progress.csv")
    # "distributed: P processes x T threads; of R s in the iterations: all-reduce S s, waiting for the
    # slowest W s, updates done by every process U s, renders and adjoint passes C s; all processes: X s
    # of those, Y CPU-seconds" (rank 0's times, then the sums over the processes), per iteration.
    local fields
    fields=$(grep '^distributed:' "$dir.log" |
             sed -E 's/.*all-reduce ([0-9.]+) s, waiting for the slowest ([0-9.]+) s, updates done by every process ([0-9.]+) s, renders and adjoint passes ([0-9.]+) s; all processes: [0-9.]+ s of those, ([0-9.]+) CPU-seconds.*/\1 \2 \3 \4 \5/')
    read -r sum wait upd comp cpu <<<"$fields"
    awk -v r="$res" -v np="$np" -v t="$threads" -v n="$iters" -v per="$per" -v s="$sum" -v w="$wait" \
        -v u="$upd" -v c="$comp" -v cpu="$cpu" -v load="$load" -v commit="$commit" -v csv="$csv" 'BEGIN {
        mb = r * r * r * 4 / 1048576
        printf "%d,%d,%d,%d,%.4f,%.4f,%.4f,%.4f,%.4f,%.4f,%.1f,%s,%s\n", r, np, t, n, per, s / n, w / n, u / n,
               c / n, cpu / n, mb, load, commit >> csv
        printf "%4d^3 (%5.1f MB)  %d x %d: %6.3f s/it; per it: all-reduce %.3f s (%4.1f %%), waiting %.3f s, " \
               "updates %.3f s, rank 0 renders+adjoint %.3f s, CPU of all %.3f s  [load %s]\n",
               r, mb, np, t, per, s / n, 100 * s / n / per, w / n, u / n, c / n, cpu / n, load
    }' | tee -a "$log"
}

for res in "${grids[@]}"; do
    run 1 "$cores" "$res"   # one process using the machine: the baseline
    run 1 1 "$res"
    run 2 1 "$res"
    run 4 1 "$res"
done

# The all-reduce alone, 2 and 4 processes.
ar=bench/results/mpi_allreduce.csv
"${mpirun[@]}" -n 2 build/bench/bench-allreduce >"$ar"
"${mpirun[@]}" -n 4 build/bench/bench-allreduce | tail -n +2 >>"$ar"
echo | tee -a "$log"
echo "all-reduce alone (min of repeats; bus bandwidth of a ring, 2 (P-1)/P bytes / time):" | tee -a "$log"
awk -F, 'NR > 1 && ($2 == 4 || $2 == 4194304 || $2 == 16777216 || $2 == 67108864) {
    printf "  %d processes, %9.0f bytes: %.3g s (median %.3g s), %.2f GB/s\n", $1, $2, $4, $5, $6 }' "$ar" | tee -a "$log"

# On paper: P nodes, each this machine (its cores as threads of one process),
# per iteration T(P) = W / min(P, shares) + U + A(P) + images + agreements,
# with W the renders and adjoint passes on one node (the CPU-seconds of the
# 1 x cores run over the cores: the work, free of the other runs' load), U
# the updates every process repeats (measured), and a ring all-reduce
# A(P) = 2 (P-1)/P * bytes / B + 2 (P-1) alpha. Work is shared by samples
# of a view, so at most views * spp processes get some.
proj=bench/results/mpi_projection.txt
awk -F, -v cores="$cores" '
    NR > 1 && $2 == 1 && $3 == cores { W[$1] = $10 / cores; U[$1] = $8; res[++n] = $1 }
    NR > 1 && $2 == 1 && $3 == 1 { U1[$1] = $8 }
    END {
        views = 8; spp = 4; pixels = 64 * 64
        # Workloads: the benchmark (8 views of 64^2 at 4 spp) and a large one, 64 views of 256^2 at 16 spp.
        split("1 512", scale, " "); split("8 64", nv, " "); split("4 16", ns, " "); split("64 256", npx, " ")
        split("bench large", name, " ")
        for (w = 1; w <= 2; w++) {
            printf "workload %s: %d views of %dx%d at %d spp (%dx the benchmark'"'"'s samples)\n", name[w], nv[w],
                   npx[w], npx[w], ns[w], scale[w]
            for (k = 1; k <= n; k++) {
                r = res[k]; bytes = 4 * r * r * r; u = U1[r] > 0 ? U1[r] : U[r]
                work = W[r] * scale[w]; shares = nv[w] * ns[w]
                img = nv[w] * npx[w] * npx[w] * 12
                t1 = work + u
                printf "  %d^3 (%.0f MB): 1 node %.3g s/iteration (W %.3g + U %.3g)\n", r, bytes / 1048576, t1, work, u
                split("10 100", gb, " "); split("20e-6 3e-6", alpha, " ")
                for (b = 1; b <= 2; b++) {
                    B = gb[b] * 1e9 / 8; a = alpha[b]
                    line = sprintf("    %3d Gb/s, alpha %2.0f us:", gb[b], a * 1e6)
                    split("8 64", ps, " ")
                    for (q = 1; q <= 2; q++) {
                        p = ps[q]; pw = p < shares ? p : shares
                        ar = 2 * (p - 1) / p * bytes / B + 2 * (p - 1) * a
                        ai = 2 * (p - 1) / p * img / B + 2 * (p - 1) * a
                        ag = 3 * 2 * log(p) / log(2) * a
                        t = work / pw + u + ar + ai + ag
                        line = line sprintf("  %2d nodes %.3g s (speedup %4.1f, all-reduce %4.1f %%, updates %4.1f %%)",
                                            p, t, t1 / t, 100 * (ar + ai) / t, 100 * u / t)
                    }
                    print line
                }
            }
        }
    }' "$csv" | tee "$proj" | tee -a "$log"
echo "wrote $csv, $ar, $proj and $log"
