#!/usr/bin/env bash
# What a device-tool run of the benchmark executes (see README, "Benchmarks"): install the carried
# wheels (Warp 1.0.2, ipctk, python-fcl: the GPU image lacks them), check the new kernels on the GPU
# with their simulator tests if GPU_TESTS=1, then run the benchmark.  Usage: bash validation/bench/run_on_gpu.sh OUTDIR [bench args]
# The wheels (ignored folder .whl/, carried to the device), fetched once where pip works:
#   python3 -m pip download --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
#     --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 -d .whl \
#     warp-lang==1.0.2 ipctk==1.6.1 python-fcl==0.7.0.11 meshio==5.3.5
set -o pipefail
out=${1:?output folder}; shift
export PYTHONUNBUFFERED=1 NUMBA_ENABLE_CUDASIM=0
wheels=${WHEELS:-.whl}  # a folder the call carries (see the device tool's notes)
if ls $wheels/*.whl >/dev/null 2>&1; then
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site $wheels/*.whl \
    && export PYTHONPATH=/tmp/site:$PWD || echo "wheel install failed: peers that need them will say so"
fi
export PYTHONPATH=${PYTHONPATH:-$PWD}
nvidia-smi --query-gpu=name,clocks.sm,clocks.max.sm,memory.total --format=csv
[ -n "$GPU_TESTS" ] && timeout ${TEST_TIMEOUT:-150} python3 -m pytest -q -p no:cacheprovider -rfs --tb=line -W ignore \
  ${GPU_TEST_FILES:-tests/test_frame_graph.py tests/test_tuned.py} 2>&1 | tail -25
timeout ${BENCH_TIMEOUT:-560} python3 -m validation.bench --out "$out" "$@" 2>&1 | tee "$out/bench_log.txt"
