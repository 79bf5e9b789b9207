#!/usr/bin/env bash
# What a device-tool run of the report executes: the carried wheels the GPU image lacks (ipctk, python-fcl,
# meshio, Warp), then the full-size report (configuration 'gpu' of validation/report/config.py; its plan and
# estimated duration are printed first). WITH_BENCH=1 runs the benchmark's folded-sheet frames before it
# (run_on_gpu.sh --scenes curtain does the curtain in a call of its own: one call holds ten minutes).
# Usage: bash validation/bench/run_report_on_gpu.sh OUTDIR   (everything ends up in OUTDIR/all.tar; the report in r/)
#   REPORT_ARGS  extra arguments of python -m validation.report (e.g. "--jobs 4" or "--config gpu-quick")
#   REPORT_TIMEOUT  seconds (default 540: the report must finish inside one ten-minute call)
out=${1:?output folder}
export PYTHONUNBUFFERED=1 NUMBA_ENABLE_CUDASIM=0
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site ${WHEELS:-.whl}/*.whl 2>&1 | grep -v WARN
export PYTHONPATH=/tmp/site:$PWD
mkdir -p "$out/b" "$out/r"
if [ "${WITH_BENCH:-0}" = 1 ]; then
  timeout ${BENCH_TIMEOUT:-200} python3 -m validation.bench --scenes folded --peers ${PEERS:-cupy,warp,ckdtree,ipctk} \
    --out "$out/b" $BENCH_ARGS 2>&1 | grep -v Warn | tail -30
fi
python3 -m validation.report --plan $REPORT_ARGS
timeout ${REPORT_TIMEOUT:-540} python3 -m validation.report --out "$out/r" $REPORT_ARGS 2>&1 | grep -v -i warn | tr '\r' '\n' \
  | tail -15
tar -cf "$out/all.tar" -C "$out" b r && rm -rf "$out/b" "$out/r"
