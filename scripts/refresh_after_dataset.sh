#!/usr/bin/env bash
# After `easnet accuracy-dataset` re-measured easnet_search/data/accuracy.csv: refit the predictor, rebuild the
# shipped fronts, and re-run the benchmarks that describe them (BENCHMARKS.md "Accuracy predictor", "Search").
# One job at a time, nothing else running (the last three time things). About 40 min on the 2-core VM.
set -euo pipefail
cd "$(dirname "$0")/.."
easnet accuracy-predictor fit --json > bench/results/predictor_fit.json
python bench/eval_predictor_real.py --json bench/results/predictor_real.json
rm -f easnet_search/latency_tables/fronts/*.json
python bench/bench_front.py --build --method union --json bench/results/fronts_union.json
python bench/eval_search_regret.py --json bench/results/search_regret.json
python bench/eval_search_regret.py --predictor bench/results/accuracy_predictor_synthetic.json \
  --json bench/results/search_regret_synthetic.json
python bench/bench_lookup.py --json bench/results/lookup.json
python bench/bench_search.py --device cpu-xeon-2c-openvino-bf16-540x960 --budgets 12 --seeds 3 --repeats 5 \
  --json bench/results/search.json
python bench/verify_search.py --device cpu-xeon-2c-openvino-bf16-540x960 --n 5 --json bench/results/verify_search.json
