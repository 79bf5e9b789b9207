#!/usr/bin/env bash
# One device call: the GPU tests, the cloth step's targets (24K and 1M curtains, 300 steps), the one-fast-
# particle frame and the per-node profile of the detection frame.  Usage: bash validation/bench/run_gpu_checks.sh OUTDIR
# The wheels the GPU image lacks travel in an ignored folder named by the call's carry (WHEELS, default .carry/wb):
#   warp-lang 1.0.2, hypothesis, sortedcontainers, tqdm, meshio (see run_on_gpu.sh for the download command).
set -o pipefail
out=${1:?output folder}
export PYTHONUNBUFFERED=1 NUMBA_ENABLE_CUDASIM=0
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site ${WHEELS:-.carry/wb}/*.whl \
  2>&1 | grep -v -i warn
export PYTHONPATH=/tmp/site:$PWD
mkdir -p "$out/r"
nvidia-smi --query-gpu=name,clocks.sm,clocks.max.sm --format=csv,noheader
timeout ${TEST_TIMEOUT:-240} python3 -m pytest -q -p no:cacheprovider -rfs --tb=short -W ignore \
  ${GPU_TEST_FILES:-tests/test_certified.py tests/test_frame_graph.py tests/test_tuned.py tests/test_stages.py tests/test_cloth.py} \
  2>&1 | tee "$out/r/tests.txt" | tail -20
timeout ${CLOTH_TIMEOUT:-120} python3 -m validation.sim.run --nx 160 --ny 150 --steps 300 --out "$out/r" 2>&1 | tail -22
timeout ${CLOTH_TIMEOUT:-150} python3 -m validation.sim.run --nx 1000 --ny 1000 --steps 300 --frames 12 \
  --out "$out/r" 2>&1 | tail -22
timeout 90 python3 -m validation.bench.fast_particle --repeats 10 --out "$out/r" 2>&1 | tail -3
timeout 90 python3 -m validation.bench.profile_frame --sizes 24000,1000000 --out "$out/r" 2>&1 | tail -45
tar -cf "$out/all.tar" -C "$out" r && rm -rf "$out/r"
