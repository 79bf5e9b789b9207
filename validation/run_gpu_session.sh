#!/usr/bin/env bash
# One device call that gathers, most important first, what this session's issues measure on a GPU, each part
# under its own time limit so that a call cut short still returns what finished (the device tool returns at most
# 8 files: the JSON records, the log and one pictures.tar, rewritten after each run that draws):
#   the 24K curtain's step (issue 15), the 1M curtain's step (issue 15), for the ratio the 24K curtain with the
#   colour-by-colour sweeps, the tiled sweep's tests, the detection frame's per-node profile (issue 14), the
#   benchmark's main table (issue 14), the property tests on the GPU (issue 12).  The parts' limits (T_*) add up
#   to 525 s.
# Usage: bash validation/run_gpu_session.sh OUTDIR   with the wheels (warp-lang, ipctk, hypothesis,
# sortedcontainers, tqdm, meshio) in the carried folder WHEELS (default .carry/wb).
# Back on the CPU: python -m validation.ingest_gpu_session OUTDIR --out figures  puts the files in place and
# prints each target of issues 14 and 15 beside what the call measured.
set -o pipefail
out=${1:?output folder}
export PYTHONUNBUFFERED=1 NUMBA_ENABLE_CUDASIM=0
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site ${WHEELS:-.carry/wb}/*.whl \
  2>&1 | grep -v -i warn
export PYTHONPATH=/tmp/site:$PWD
log="$out/session_log.txt"
mkdir -p "$out"
rm -rf /tmp/runs /tmp/pics  # a second call on a warm machine starts clean
mkdir -p /tmp/runs
{
nvidia-smi --query-gpu=name,clocks.sm,clocks.max.sm --format=csv,noheader
timeout ${T_CLOTH:-80} python3 -m validation.run_curtain --nx 160 --ny 150 --steps 300 --frames 24 --out /tmp/runs/c24 \
  2>&1 | grep -v "it/s\]" | tail -25
pictures() { mkdir -p /tmp/pics; cp "$@" /tmp/pics/ 2>/dev/null; tar -C /tmp/pics -cf "$out/pictures.tar" .; }
cp /tmp/runs/c24/*.json "$out/" 2>/dev/null
pictures /tmp/runs/c24/*.png /tmp/runs/c24/*.gif
timeout ${T_CLOTH_1M:-90} python3 -m validation.run_curtain --nx 1000 --ny 1000 --steps 300 --frames 0 \
  --out /tmp/runs/c1m 2>&1 | grep -v "it/s\]" | tail -25
cp /tmp/runs/c1m/*.json "$out/" 2>/dev/null
pictures /tmp/runs/c1m/*.png
# the same curtain with the strain sweeps launched a colour at a time: what the tiled sweep saves, in this run
timeout ${T_CLOTH_COLOURS:-40} python3 -m validation.run_curtain --nx 160 --ny 150 --steps 60 --frames 0 --sweep colours \
  --out /tmp/runs/c24c 2>&1 | grep -v "it/s\]" | grep -E "step_ms|max_strain|frozen|graph|eager|wrote|Error|error" | tail -14
cp /tmp/runs/c24c/*.json "$out/" 2>/dev/null
# the tiled sweep against the colour launches with real concurrency (256 threads a block, blocks in parallel)
# (on a GPU each compared step also runs the float64 twin 33 times for its tolerance: 0.5 to 1 s a step)
timeout ${T_TILED_TESTS:-75} python3 -m pytest -q -p no:cacheprovider -rfs --tb=short -W ignore tests/test_cloth_tiled.py \
  tests/test_cloth.py -k "tiled" 2>&1 | tail -6
timeout ${T_PROFILE:-60} python3 -m validation.profile_frame --sizes 24000,1000000 --out "$out" 2>&1 | tail -45
# BENCH_ARGS replaces the benchmark's selection (a shorter call when device time is short)
timeout ${T_BENCH:-150} python3 -m validation.bench ${BENCH_ARGS:---sizes 24000,1000000 --repeats 10 --budget-s 10 \
  --scenes folded,curtain --methods spatial-hash,spatial-hash-layers,balanced-tiled,hierarchy \
  --graphs spatial-hash,spatial-hash-layers,balanced-direct \
  --peers warp,warp+graph,warp-bvh,warp-bvh+graph,cupy,ipctk --sweeps versions} --out /tmp/runs/bench 2>&1 \
  | grep -v -i warn | tail -50
cp /tmp/runs/bench/bench.json "$out/" 2>/dev/null  # the picture is redrawn here by bench --merge
timeout ${T_TESTS:-30} python3 -m pytest -q -p no:cacheprovider -rfs --tb=short -W ignore tests/test_certified.py \
  -k "float64_finds or device_inputs" 2>&1 | tail -8
} 2>&1 | tee "$log"
