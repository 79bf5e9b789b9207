#!/usr/bin/env bash
# The one device call for everything this repository measures on a GPU, each part under its own time limit so
# that a call cut short still returns what finished (the device tool returns at most 8 files: the JSON records,
# the log and one pictures.tar, rewritten after each run that draws).  The parts, in order:
#   suite            the test suite with the simulator off (python -m validation.bench.gpu_tests): gpu_tests.json
#   curtain-24K, curtain-1M, curtain-24K-tiled, curtain-1M-tiled   the cloth step (validation.sim.run)
#   tiled-tests      the tiled sweep against the colour launches, blocks really in parallel
#   profile-*, walk-detail-*, overhead    the detection frame's per-node profile, ncu's sections, DetectGraph.run()
#   profile-runs, profile-runs-chain, profile-runs-full, profile-runs-wide   spatial-hash-runs' per-node profile
#                    at 24K and 1M as built, with the entry's tests as a chain of ands (KERNELS_RUNS_EAGER_ENTRY=0),
#                    with all 27 cells (KERNELS_RUNS_HALF_SHELL=0), and with cells twice the reach
#                    (KERNELS_RUNS_CELL_FACTOR=2): off by default (T_PROFILE_RUNS, each part's limit; 30 s should do)
#   bench            the benchmark (BENCH_ARGS replaces its selection): bench.json; its peers are the Warp peers of
#                    issue 33 as one graph a frame (tuned HashGrid, sort-based grid, Bvh, the old 128^3 HashGrid)
#   peers            the same peers against our captured walks at 24K, 96K, 384K and 1M (PEERS_ARGS replaces its
#                    selection), into the same bench.json: off by default (T_PEERS), about 4 minutes estimated
#   scale-10M        the benchmark at 10,000,000 particles (curtain and folded), the captured spatial-hash walks only
#                    (the eager spatial-hash beside them, which validates the frame), no float64 check (above
#                    --check-up-to 1000000), no peers, no sweeps (SCALE_ARGS replaces its selection), into the same
#                    bench.json: off by default (T_SCALE); a frame needs an estimated 2,163,411,372 B (2.16 GB) of
#                    device memory with spatial-hash (kernels.memory.bytes_needed(10_000_000, 20_000_000,
#                    "spatial-hash") on a GPU's layout: 161 B a particle plus 20 B a slot of 2 n slots), and its
#                    host side is heavy: building the 10M curtain took 48 s and 16 GB of host memory on a CPU (the
#                    folded sheet 7 s), before its 30 settle steps; give it 400 s or more
#   certify          the device's certified time of impact on far-closing grazing pairs against float64
#                    (python -m validation.bench.certify; CERTIFY_ARGS replaces its --cases 10000000), its record
#                    (kind "certification": cases, missed, late, seeds) into the same bench.json: off by default
#                    (T_CERTIFY); estimated at under a minute for 1e7: the float64 judge takes about 19 s a
#                    million pairs on one CPU core (measured without a GPU) and runs in 8 processes
#   bench-base       the same benchmark run from another checkout (BASE, a folder the call carries, such as the
#                    code before a change: git archive REV kernels validation pyproject.toml | tar -x -C .carry/base):
#                    bench_base.json, so that before and after are timed on one device in one call
#   property-tests   the property and capture tests only a GPU runs (they are also in the suite)
#   report           the validation report (REPORT_ARGS, e.g. "--config gpu --jobs 12"): report.tar
# Each part's limit is T_<PART> in seconds (0 skips it; suite, peers, scale-10M, certify, bench-base, report, the
# runs' profiles and the 1M tiled and uncapped runs are 0 unless asked for); the defaults add up to about 585 s: call it with the tool's
# timeout at 590 s.
# Each part ends with a line "== <part>: exit <status> after <s> s of its <limit> s" (124: cut off by its limit;
# a cut-off curtain run still writes the steps it took, and the benchmark writes after every frame).
# Usage: bash validation/bench/run_gpu_session.sh OUTDIR   with the wheels the GPU image lacks (greenlet, ipctk,
# python-fcl, meshio; warp-lang 1.0.2 for the Warp peers) in the carried folder WHEELS (default .whl), fetched
# where pip works as the device tool's README says (cp312, manylinux, --no-deps).  A call carries 64 MiB with the
# tracked tree (about 8 MB): the 55 MB Warp wheel fits beside ipctk and meshio but not python-fcl too, so a call for
# the peers (bench, peers) carries its own folder (WHEELS=.whl_peers: warp-lang, ipctk, meshio) and the suite and
# the report another (.whl: greenlet, ipctk, python-fcl, meshio).
# Back on the CPU: python -m validation.bench.ingest_gpu_session OUTDIR --out figures  puts the files in place and
# prints each target of the open issues beside what the call measured.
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
for wheel in "${WHEELS:-.whl}"/*.whl; do
  if python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site "$wheel" \
       > /tmp/pip.txt 2>&1; then
    echo "installed $(basename "$wheel")"
  else
    echo "FAILED to install $(basename "$wheel"):"
    grep -v -i warn /tmp/pip.txt | tail -n 3
  fi
done

# the suite first: a GPU's rounding (FMA) and atomics (any order) are what the simulator cannot show
# (its deadline 45 s inside the part's limit, so that pytest is interrupted and still writes what finished)
TAIL=${SUITE_TAIL:-40} part suite "${T_SUITE:-0}" python3 -m validation.bench.gpu_tests --workers "${SUITE_WORKERS:-8}" \
  --dist "${SUITE_DIST:-loadfile}" --deadline "$(( ${T_SUITE:-0} > 90 ? ${T_SUITE:-0} - 45 : ${T_SUITE:-1} ))" --out "$out"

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

# the row-run walk's nodes at 1M and 24K (kernels.spatial_hash_runs: nine ranges instead of 27 buckets), beside the
# profile of spatial-hash above, for the before-and-after of the walk on one device
TAIL=12 part profile-runs "${T_PROFILE_RUNS:-0}" python3 -m validation.bench.profile_frame --sizes 24000,1000000 \
  --method spatial-hash-runs --out "$out"
# the same with the entry's tests as a chain of "and"s (KERNELS_RUNS_EAGER_ENTRY=0): what the runs alone buy
TAIL=12 part profile-runs-chain "${T_PROFILE_RUNS:-0}" env KERNELS_RUNS_EAGER_ENTRY=0 \
  python3 -m validation.bench.profile_frame --sizes 24000,1000000 --method spatial-hash-runs --out "$out"
# with all 27 cells (KERNELS_RUNS_HALF_SHELL=0): what the half shell buys
TAIL=12 part profile-runs-full "${T_PROFILE_RUNS:-0}" env KERNELS_RUNS_HALF_SHELL=0 \
  python3 -m validation.bench.profile_frame --sizes 24000,1000000 --method spatial-hash-runs --out "$out"
# and with cells twice the reach (KERNELS_RUNS_CELL_FACTOR=2): four runs of two cells, the whole window
TAIL=12 part profile-runs-wide "${T_PROFILE_RUNS:-0}" env KERNELS_RUNS_CELL_FACTOR=2 \
  python3 -m validation.bench.profile_frame --sizes 24000,1000000 --method spatial-hash-runs --out "$out"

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
  --graphs spatial-hash,spatial-hash-layers,spatial-hash-rows,spatial-hash-runs,spatial-hash-runs-layers,balanced-direct \
  --peers warp+graph,warp-sort+graph,warp-bvh+graph,warp-grid128+graph,cupy,ipctk --sweeps versions,scans} \
  --out /tmp/runs/bench
# the peers at every size of issue 33 (24K to 1M, both scenes), against our captured walks, each checked against the
# float64 reference first; written into the same folder, so bench.json holds both parts (0, its default, skips it)
TAIL=60 part peers "${T_PEERS:-0}" python3 -m validation.bench ${PEERS_ARGS:---sizes 24000,96000,384000,1000000 \
  --repeats 10 --budget-s 30 --scenes curtain,folded --methods spatial-hash,spatial-hash-runs \
  --graphs spatial-hash,spatial-hash-layers,spatial-hash-rows,spatial-hash-runs,spatial-hash-runs-layers \
  --peers warp+graph,warp-sort+graph,warp-bvh+graph,warp-grid128+graph --sweeps none} --out /tmp/runs/bench
# the benchmark at 10M particles: the captured spatial-hash walks, both scenes, no float64 check (above 1M), no
# peers or sweeps, into the same folder (0, its default, skips it)
TAIL=30 part scale-10M "${T_SCALE:-0}" python3 -m validation.bench ${SCALE_ARGS:---sizes 10000000 --repeats 5 \
  --budget-s 60 --scenes curtain,folded --methods spatial-hash \
  --graphs spatial-hash,spatial-hash-layers,spatial-hash-rows,spatial-hash-runs,spatial-hash-runs-layers \
  --check-up-to 1000000 --peers= --sweeps none} \
  --out /tmp/runs/bench
# the device certification of the time of impact (1e7 pairs by default), batch by batch, its record rewritten into
# the same bench.json after every batch (0, its default, skips it; exit 1 when any pair is missed or late)
TAIL=6 part certify "${T_CERTIFY:-0}" python3 -m validation.bench.certify ${CERTIFY_ARGS:---cases 10000000} \
  --out /tmp/runs/bench
kill "$copier" 2>/dev/null
cp /tmp/runs/bench/bench.json "$out/" 2>/dev/null  # the picture is redrawn here by bench --merge

# the same benchmark from another checkout (BASE), for a before-and-after on one device
if [ -n "${BASE:-}" ]; then
  TAIL=30 part bench-base "${T_BENCH_BASE:-0}" env PYTHONPATH="/tmp/site:$PWD/$BASE" bash -c "cd '$BASE' && python3 -m \
    validation.bench ${BENCH_ARGS:---sizes 24000,1000000 --repeats 10 --budget-s 10 --scenes curtain,folded} \
    --out /tmp/runs/bench_base"
  cp /tmp/runs/bench_base/bench.json "$out/bench_base.json" 2>/dev/null
fi

# the property tests and the capture tests that only a GPU runs (the graph replayed through the driver's handles,
# both capture routes)
TAIL=8 part property-tests "${T_TESTS:-30}" python3 -m pytest -q -p no:cacheprovider -rfs --tb=short -W ignore \
  tests/test_certified.py tests/test_frame_graph.py -k "float64_finds or device_inputs or on_a_gpu"

# the validation report (REPORT_ARGS), as one tar of its folder
TAIL=20 part report "${T_REPORT:-0}" python3 -m validation.report --out /tmp/runs/report ${REPORT_ARGS:-}
[ -d /tmp/runs/report ] && tar -C /tmp/runs -cf "$out/report.tar" report
} 2>&1 | tee "$log"
