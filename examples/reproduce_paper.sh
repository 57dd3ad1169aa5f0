#!/usr/bin/env bash
# The pipeline of Arfa, Vogginger, Mayr, "Hardware-Aware Fine-Tuning of Spiking Q-Networks on the
# SpiNNaker2 Neuromorphic Platform" (arXiv:2507.23562, 2025), for CartPole-v0 and Acrobot-v1:
#
#   1. train      qsnn train --preset ...         (the paper's network and DQN)
#   2. convert    qsnn convert --lambda L          (8-bit weights, the paper's formula and lambda)
#   3. run        qsnn run  (before tuning)        (closed loop on the emulator)
#   4. tune       qsnn tune                        (the paper's threshold grid search, 5 episodes)
#   5. run        qsnn run  (after tuning)         (the same episodes)
#   6. bench      qsnn bench                       (latency, power and energy per inference)
#   7. table      python examples/paper_table.py   (the paper's numbers beside these)
#
# Usage: bash examples/reproduce_paper.sh [--quick] [--out DIR] [--force] [--backends LIST]
#
#   --quick          minutes instead of hours: a tiny training run shows the preset works, and the
#                    pipeline goes on from the shipped checkpoints trained with those settings;
#                    fewer episodes everywhere
#   --out DIR        where every step's files go (default: a new reproduce-paper-<time> folder);
#                    an existing non-empty DIR is refused unless --force
#   --force          write into an existing DIR, replacing this script's earlier results there
#   --backends LIST  qsnn bench backends (default emulator,torch; add spinnaker2 with a board)
#
# Needs qsnn and python3 with dsqn-sdk installed on PATH (e.g. source .venv/bin/activate).
set -Eeuo pipefail  # -E: the ERR trap below also fires inside the functions

QUICK=0
FORCE=0
OUT=""
BACKENDS="emulator,torch"
while [ $# -gt 0 ]; do
    case "$1" in
        --quick) QUICK=1 ;;
        --force) FORCE=1 ;;
        --out) OUT="${2:?--out needs a folder}"; shift ;;
        --backends) BACKENDS="${2:?--backends needs a list}"; shift ;;
        -h|--help) sed -n '2,23p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "reproduce_paper: unknown option $1 (see --help)" >&2; exit 2 ;;
    esac
    shift
done
OUT="${OUT:-reproduce-paper-$(date +%Y%m%d-%H%M%S)}"
if [ -d "$OUT" ] && [ -n "$(ls -A "$OUT")" ]; then
    if [ "$FORCE" -ne 1 ]; then
        echo "reproduce_paper: $OUT exists and is not empty; choose another --out or add --force" >&2
        exit 2
    fi
    rm -rf "$OUT/CartPole-v0" "$OUT/Acrobot-v1" "$OUT/paper_table.md"
fi
mkdir -p "$OUT"
HERE="$(cd "$(dirname "$0")" && pwd)"
SHIPPED="$(python3 -c 'import dsqn_sdk.models as m, os; print(os.path.dirname(m.__file__))')"

if [ "$QUICK" -eq 1 ]; then
    TRAIN_BUDGET=(--max-episodes 2 --eval-every 1 --eval-episodes 1)
    CHECK_OBSERVATIONS=50   # the conversion's fidelity check
    RUN_EPISODES=20
    BENCH=(--episodes 2 --warmup 10 --energy-window 0.5)
else
    TRAIN_BUDGET=()         # the preset's own budget
    CHECK_OBSERVATIONS=300
    RUN_EPISODES=100
    BENCH=(--episodes 10)
fi
RUN_SEED=1000               # qsnn tune uses env seeds 0..4; the runs use 1000 onwards

STEP=""
trap 'echo "reproduce_paper: step \"$STEP\" failed; the earlier steps are in $OUT" >&2' ERR

# step NAME JSON COMMAND...: run COMMAND, keeping its JSON report only if it succeeds
step() {
    STEP="$1"
    local json="$2"
    shift 2
    echo "== $STEP: $*" >&2
    "$@" > "$json.partial"
    mv "$json.partial" "$json"
}

# pipeline TASK PRESET LAMBDA SHIPPED_CHECKPOINT
pipeline() {
    local task="$1" preset="$2" lambda="$3" shipped="$4"
    local dir="$OUT/$task"
    mkdir -p "$dir"
    step "$task train" "$dir/train.json" \
        qsnn train --preset "$preset" "${TRAIN_BUDGET[@]}" -o "$dir/train.pt" --json --quiet
    local checkpoint="$dir/train.pt"
    if [ "$QUICK" -eq 1 ]; then
        checkpoint="$SHIPPED/$shipped"   # a 2-episode network learns nothing: go on from the shipped one
    fi
    echo "$checkpoint" > "$dir/checkpoint.txt"
    step "$task convert" "$dir/convert.json" \
        qsnn convert "$checkpoint" -o "$dir/model.qsnn" --lambda "$lambda" --max per-layer --rounding floor \
        --check-observations "$CHECK_OBSERVATIONS" --json
    step "$task run (converted)" "$dir/run-converted.json" \
        qsnn run "$dir/model.qsnn" --backend emulator --episodes "$RUN_EPISODES" --seed "$RUN_SEED" --json
    step "$task tune" "$dir/tune.json" \
        qsnn tune "$dir/model.qsnn" -o "$dir/tuned.qsnn" --backend emulator --episodes 5 --json
    step "$task run (tuned)" "$dir/run.json" \
        qsnn run "$dir/tuned.qsnn" --backend emulator --episodes "$RUN_EPISODES" --seed "$RUN_SEED" --json
    step "$task bench" "$dir/bench.json" \
        qsnn bench "$dir/tuned.qsnn" --backends "$BACKENDS" "${BENCH[@]}" --seed "$RUN_SEED" --json
}

# the paper's lambda: 3 for CartPole-v0, 32 for Acrobot-v1 (its Section III-B)
pipeline CartPole-v0 cartpole-paper 3 cartpole-pretrained.pt
pipeline Acrobot-v1 acrobot-dqn 32 acrobot.pt

STEP="table"
python3 "$HERE/paper_table.py" "$OUT" > "$OUT/paper_table.md.partial"
mv "$OUT/paper_table.md.partial" "$OUT/paper_table.md"
cat "$OUT/paper_table.md"
echo "reproduce_paper: every step's JSON report and the table are in $OUT" >&2
