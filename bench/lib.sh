# Shell helpers shared by bench/run and the other bench scripts (sourced, not
# run). The C benchmarks get the same columns from bench_util.c.
#
#   bench_machine_cores / bench_cpu_model / bench_commit   the CSV's machine and commit columns
#   bench_csv_header FILE HEADER                            writes HEADER if FILE is new or empty
#   bench_time_cmd OUT -- CMD...                            runs CMD, appends "wall_s peak_rss_mb" to OUT
#   bench_median / bench_min                                of numbers on stdin, one per line
#   bench_section NAME                                      prints and records each section's wall time
#   bench_png NAME                                          the chart's path, bench/charts/NAME.png
#   bench_check_png FILE                                    warns when a chart exceeds 60 KB

bench_machine_cores() { nproc; }

# The CPU model, with commas and quotes replaced so it is one CSV field.
bench_cpu_model() {
    awk -F': *' '/^model name/ { gsub(/[,"]/, ";", $2); print $2; exit }' /proc/cpuinfo
}

# Short commit hash, "-dirty" when tracked files differ from it.
bench_commit() {
    local c
    c=$(git rev-parse --short HEAD 2>/dev/null || echo unknown)
    if [ "$c" != unknown ] && ! git diff --quiet HEAD -- 2>/dev/null; then
        c="$c-dirty"
    fi
    echo "$c"
}

bench_csv_header() {
    [ -s "$1" ] || echo "$2" >"$1"
}

# Runs a command under /usr/bin/time; appends its wall time (s) and peak RSS
# (MB) as one line to OUT. The command's own output goes to stdout.
bench_time_cmd() {
    local out=$1
    shift
    [ "$1" = "--" ] && shift
    local tf
    tf=$(mktemp)
    /usr/bin/time -f "%e %M" -o "$tf" "$@"
    awk '{ printf "%s %.1f\n", $1, $2 / 1024 }' "$tf" >>"$out"
    rm -f "$tf"
}

bench_median() {
    sort -g | awk '{ v[NR] = $1 } END { if (NR == 0) print "nan"; else if (NR % 2) print v[(NR + 1) / 2];
                                        else print (v[NR / 2] + v[NR / 2 + 1]) / 2 }'
}

bench_min() {
    sort -g | head -n 1
}

# Section timing: each call closes the previous section.
bench_section_name=""
bench_section_start=0
bench_section() {
    local now
    now=$(date +%s.%N)
    if [ -n "$bench_section_name" ]; then
        awk -v n="$bench_section_name" -v a="$bench_section_start" -v b="$now" \
            'BEGIN { printf "bench/run: section %s took %.0f s\n", n, b - a }' | tee -a bench/results/timing.txt
    fi
    bench_section_name=$1
    bench_section_start=$now
    [ -n "$1" ] && echo "== $1" >&2
    return 0
}

bench_png() { echo "bench/charts/$1.png"; }

bench_check_png() {
    local size
    size=$(stat -c %s "$1" 2>/dev/null || echo 0)
    if [ "$size" -gt 61440 ]; then
        echo "bench/run: warning: $1 is $((size / 1024)) KB (the charts should stay under 60 KB)" >&2
    fi
    echo "wrote $1 ($((size / 1024)) KB)"
}
