#!/usr/bin/env bash
# One device call that gathers, most important first, what this session's issues measure on a GPU, each part
# under its own time limit so that a call cut short still returns what finished (the device tool returns at most
# 8 files: the JSON records, the log and one pictures.tar, rewritten after each run that draws):
#   the 24K curtain's step (issue 15), the 1M curtain's step (issue 15), for the ratio the 24K curtain with the
#   tiled sweeps (TILED_STEPS of them, default 60), the tiled sweep's tests, the detection frame's
#   per-node profile at 24K and at 1M and the row walk's at 24K, ncu's sections on the walk at 24K and 1M,
#   DetectGraph.run() taken apart (issue 14), the benchmark's main table (issue 14: every scene at 24K, the
#   count versions, then 1M), the property tests and the graph-capture tests on the GPU (issue 12).  The parts'
#   limits (T_*) add up to 585 s (556 s with T_TESTS=1): call it with the tool's timeout at 590 s.  A part's
#   limit of 0 skips it; profile-1M-uncapped and curtain-1M-tiled are 0 unless asked for.
# Each part ends with a line "== <part>: exit <status> after <s> s of its <limit> s" (124: cut off by its limit;
# a cut-off curtain run still writes the steps it took, and the benchmark writes after every frame).
# Usage: bash validation/bench/run_gpu_session.sh OUTDIR   with the wheels (warp-lang, ipctk, hypothesis,
# sortedcontainers, tqdm, meshio) in the carried folder WHEELS (default .carry/wb).
# Back on the CPU: python -m validation.bench.ingest_gpu_session OUTDIR --out figures  puts the files in place and
# prints each target of issues 14 and 15 beside what the call measured.
set -o pipefail
out=${1:?output folder}
export PYTHONUNBUFFERED=1 NUMBA_ENABLE_CUDASIM=0
export PYTHONPATH=/tmp/site:$PWD
log="$out/session_log.txt"
mkdir -p "$out"
rm -rf /tmp/runs /tmp/pics /tmp/site  # a second call on a warm machine starts clean
mkdir -p /tmp/runs

# tqdm redraws one line with carriage returns: keep only its last state
keep_last_progress() { tr '\r' '\n' | awk '/it\/s\]|s\/it\]/ {p = $0; next} {print} END {if (p != "") print p}'; }

# part NAME LIMIT CMD...: CMD under LIMIT seconds (then TERM, and KILL 10 s later), its output's tail, its status
part() {
  local name=$1 limit=$2
  shift 2
  if [ "$limit" -lt 1 ]; then
    echo "== $name: skipped (limit $limit s)"
    return
  fi
  local t0=$SECONDS
  timeout -k 10 "$limit" "$@" 2>&1 | keep_last_progress | grep -v -i "warn" | tail -n "${TAIL:-30}"
  local rc=${PIPESTATUS[0]}
  local why=""
  [ "$rc" = 124 ] && why=": cut off by its limit"
  [ "$rc" = 137 ] && why=": killed 10 s after its limit"
  echo "== $name: exit $rc after $((SECONDS - t0)) s of its $limit s$why"
}

pictures() { mkdir -p /tmp/pics; cp "$@" /tmp/pics/ 2>/dev/null; tar -C /tmp/pics -cf "$out/pictures.tar" .; }

{
nvidia-smi --query-gpu=name,clocks.sm,clocks.max.sm --format=csv,noheader
# one wheel at a time: a wheel pip refuses costs only what needs it, and says so here
for wheel in "${WHEELS:-.carry/wb}"/*.whl; do
  if python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site "$wheel" \
       > /tmp/pip.txt 2>&1; then
    echo "installed $(basename "$wheel")"
  else
    echo "FAILED to install $(basename "$wheel"):"
    grep -v -i warn /tmp/pip.txt | tail -n 3
  fi
done

part curtain-24K "${T_CLOTH:-60}" python3 -m validation.sim.run --nx 160 --ny 150 --steps 300 --frames 24 \
  --out /tmp/runs/c24
cp /tmp/runs/c24/*.json "$out/" 2>/dev/null
pictures /tmp/runs/c24/*.png /tmp/runs/c24/*.gif

part curtain-1M "${T_CLOTH_1M:-50}" python3 -m validation.sim.run --nx 1000 --ny 1000 --steps 300 --frames 0 \
  --out /tmp/runs/c1m
cp /tmp/runs/c1m/*.json "$out/" 2>/dev/null
pictures /tmp/runs/c1m/*.png

# the same curtain with the tiled sweep (one launch a sweep), the version beside the default, in this run
TAIL=14 part curtain-24K-tiled "${T_CLOTH_TILED:-40}" python3 -m validation.sim.run --nx 160 --ny 150 \
  --steps "${TILED_STEPS:-60}" --frames 0 --sweep tiled --out /tmp/runs/c24t
cp /tmp/runs/c24t/*.json "$out/" 2>/dev/null

# the 1M curtain with the tiled sweep, for the ratio at 1M (0, its default, skips it)
TAIL=14 part curtain-1M-tiled "${T_CLOTH_1M_TILED:-0}" python3 -m validation.sim.run --nx 1000 --ny 1000 \
  --steps 300 --frames 0 --sweep tiled --out /tmp/runs/c1mt
cp /tmp/runs/c1mt/*.json "$out/" 2>/dev/null

# the tiled sweep against the colour launches with real concurrency (256 threads a block, blocks in parallel)
# (on a GPU each compared step also runs the float64 twin 33 times for its tolerance: 0.5 to 1 s a step)
TAIL=8 part tiled-tests "${T_TILED_TESTS:-45}" python3 -m pytest -q -p no:cacheprovider -rfs --tb=short -W ignore \
  tests/test_cloth_tiled.py tests/test_cloth.py -k "tiled"

# one profiled process a size, so that the 1M frame running long cannot take the 24K table with it
profile_24k=$(( ${T_PROFILE:-50} * 2 / 5 ))
TAIL=25 part profile-24K "$profile_24k" python3 -m validation.bench.profile_frame --sizes 24000 --out "$out"
TAIL=25 part profile-1M "$(( ${T_PROFILE:-50} - profile_24k ))" python3 -m validation.bench.profile_frame --sizes 1000000 \
  --out "$out"

# the 1M frame's nodes with the walk's register cap lifted: the other side of kernels.spatial_hash.WALK_MAX_REGISTERS
# (0, its default, skips it)
TAIL=12 part profile-1M-uncapped "${T_PROFILE_UNCAPPED:-0}" env KERNELS_WALK_MAX_REGISTERS=0 \
  python3 -m validation.bench.profile_frame --sizes 1000000 --out "$out"

# the rows walk's nodes at 24K; ncu's sections on the walk at 24K (rows) and 1M (one thread a particle), as text
TAIL=12 part profile-24K-rows "${T_PROFILE_ROWS:-25}" python3 -m validation.bench.profile_frame --sizes 24000 \
  --method spatial-hash-rows --out "$out"
walk_24k=$(( ${T_WALK_DETAIL:-70} * 2 / 5 ))
TAIL=6 part walk-detail-24K "$walk_24k" python3 -m validation.bench.profile_frame --detail --sizes 24000 \
  --method spatial-hash-rows --out "$out"
TAIL=6 part walk-detail-1M "$(( ${T_WALK_DETAIL:-70} - walk_24k ))" python3 -m validation.bench.profile_frame --detail \
  --sizes 1000000 --out "$out"

# DetectGraph.run() taken apart at 24K: the host's share of a captured frame
TAIL=8 part overhead "${T_OVERHEAD:-35}" python3 -m validation.bench.graph_overhead --n 24000 \
  --methods spatial-hash,spatial-hash-rows --out "$out"

# BENCH_ARGS replaces the benchmark's selection (a shorter call when device time is short).  bench.json is
# rewritten after every frame; a copier brings it to OUTDIR every 10 s, so that a call the device tool ends
# during the benchmark still returns what it measured
( while sleep 10; do cp /tmp/runs/bench/bench.json "$out/" 2>/dev/null; done ) &
copier=$!
TAIL=50 part bench "${T_BENCH:-180}" python3 -m validation.bench ${BENCH_ARGS:---sizes 24000,1000000 --repeats 10 \
  --budget-s 10 --scenes curtain,folded --methods spatial-hash,spatial-hash-layers,balanced-tiled,hierarchy \
  --graphs spatial-hash,spatial-hash-layers,spatial-hash-rows,balanced-direct \
  --peers warp,warp+graph,warp-bvh,warp-bvh+graph,cupy,ipctk --sweeps versions,scans} --out /tmp/runs/bench
kill "$copier" 2>/dev/null
cp /tmp/runs/bench/bench.json "$out/" 2>/dev/null  # the picture is redrawn here by bench --merge

# the property tests and the capture tests that only a GPU runs (the graph replayed through the driver's handles,
# both capture routes)
TAIL=8 part property-tests "${T_TESTS:-30}" python3 -m pytest -q -p no:cacheprovider -rfs --tb=short -W ignore \
  tests/test_certified.py tests/test_frame_graph.py -k "float64_finds or device_inputs or on_a_gpu"
} 2>&1 | tee "$log"
