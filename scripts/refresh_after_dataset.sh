#!/usr/bin/env bash
# After `easnet accuracy-dataset` re-measured easnet_search/data/accuracy.csv: refit the predictor, rebuild the
# shipped fronts, and re-run the benchmarks that describe them (BENCHMARKS.md "Accuracy predictor", "Search").
# One job at a time, nothing else running (the last three time things). About 40 min on the 2-core VM.
set -euo pipefail
cd "$(dirname "$0")/.."
easnet accuracy-predictor fit --json > bench/results/predictor/fit.json
python bench/predictor.py real --json bench/results/predictor/real_pair.json
rm -f easnet_search/latency_tables/fronts/*.json
python bench/search.py fronts --build --method union --json bench/results/search/fronts.json
python bench/answers.py regret --json bench/results/answers/regret.json
python bench/answers.py regret --predictor bench/results/predictor/synthetic_protocol_predictor.json \
  --json bench/results/answers/regret_synthetic_protocol_predictor.json
python bench/search.py lookup --json bench/results/search/lookup.json
python bench/search.py evolution --device cpu-xeon-2c-openvino-bf16-540x960 --budgets 12 --seeds 3 --rounds 5 \
  --json bench/results/search/evolution_vs_random.json
python bench/answers.py verify --device cpu-xeon-2c-openvino-bf16-540x960 --n 5 --json bench/results/answers/verify.json
