#!/usr/bin/env bash
# Issue 17's GPU measurement as one prepared device run (not yet run: no GPU was lent so far).
#
#   bash benchmarks/device_population_gpu.sh fetch   # here, first: wheels into .whl/ (ignored)
#   bash benchmarks/device_population_gpu.sh run     # there: one device call, carry [".whl"]
#
# The device image has Python 3.12 with a CUDA torch, numpy, rich, typer, pyyaml and matplotlib,
# no network, and not the rest of etgl's needs: `fetch` downloads those wheels for it; `run`
# installs them and this checkout into /tmp/site, prints the GPU, then the stacked update's
# milliseconds per member-update on the GPU against single CPU runs at K = 1, 10, 64, and a
# whole Wall-maze ddpg population of 10 with its update on the GPU against 10 single runs
# (tables also in $OUT). About 6 minutes there.
set -euo pipefail
cd "$(dirname "$0")/.."
WHEELS=(pydantic==2.14.4 pydantic_core==2.50.5 annotated-types==0.8.0 typing-inspection==0.4.5
    gymnasium==1.4.0 Farama-Notifications==0.0.6 tomli_w==1.2.0 cloudpickle==3.1.3)
PLATFORMS=(manylinux_2_28_x86_64 manylinux_2_17_x86_64 manylinux2014_x86_64)
case "${1:-}" in
fetch)
    grep -qx '/.whl/' .git/info/exclude 2>/dev/null || echo '/.whl/' >>.git/info/exclude
    python3 -m pip download --no-deps --only-binary=:all: --python-version 3.12 \
        --implementation cp "${PLATFORMS[@]/#/--platform=}" -d .whl "${WHEELS[@]}"
    ;;
run)
    site=/tmp/site out=${OUT:-/tmp/etgl-gpu}
    mkdir -p "$out"
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
        --target "$site" .whl/*.whl
    python3 -m pip install -q --no-index --no-deps --no-build-isolation --no-compile \
        --target "$site" .
    export PYTHONPATH=$site PYTHONUNBUFFERED=1
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$out/gpu.txt"
    python3 benchmarks/bench_population_update.py --ks 1,10,64 --rounds 30 --device cuda \
        | tee "$out/update-cuda.txt"
    python3 benchmarks/bench_population.py --k 10 --frames 10000 --warmup 2000 \
        --configs wallmaze:ddpg --device cuda | tee "$out/population-cuda.txt"
    ;;
*)
    echo "usage: $0 fetch|run" >&2
    exit 2
    ;;
esac
