set -x
export DEEPNNCAR_CACHE=/tmp/dnc-cache-integ3
for r in 1 2; do
  (cd /work/wt/integ3 && .venv/bin/deepnncar bench --out /tmp/cvab-before-$r.json --strategy cv --duration 20 --start zygote --frames 100 --hops 200)
  (cd /work/wt/cvthreads && .venv/bin/deepnncar bench --out /tmp/cvab-after-$r.json --strategy cv --duration 20 --start zygote --frames 100 --hops 200)
done
