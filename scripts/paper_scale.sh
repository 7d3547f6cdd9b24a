#!/usr/bin/env bash
# Every training run behind docs/results.md at paper scale (issue 7): 4 seeds x 5000 episodes per
# cell of Table III and Figs. 4-7, Fig. 4's 30° beam to 15,000 episodes (and the best recipe at 2v3 / 2v4),
# and the ablation table.
# One resumable job: finished runs are skipped, unfinished ones resume from their checkpoint, so it
# can be stopped and started again at any time. Most useful first. Then `jam report`.
#
#   scripts/paper_scale.sh --dry-run              # what is left to train and evaluate, per step
#   scripts/paper_scale.sh --workers 2            # on this machine
#   scripts/paper_scale.sh --address auto         # on a Ray cluster (README: sweeps on several hosts)
#
# Extra arguments go to every `jam sweep` / `jam ablate` (--dry-run, --workers, --address, --json).
set -euo pipefail
cd "$(dirname "$0")/.."
[ -n "${AMENT_PREFIX_PATH:-}" ] || source ./env.sh
jam() { python -m jam_training.cli "$@"; }
SEEDS=0,1,2,3

step() { echo "== $1" >&2; shift; jam "$@"; }

# the baselines first: evaluation only, minutes
step "Figs. 5, 6: the centralized oracle at every p_m (2v2), 100 evaluation episodes x 4 sets" \
  sweep --scenarios paper_2v2 --noise 0.05,0.2,0.3 --strategies oracle --seeds $SEEDS --episodes 5000 \
  --eval-episodes 100 "$@"
step "Figs. 5-7: the heuristic with the best recipe's filter at every p_m, 100 evaluation episodes x 4 sets" \
  sweep --recipe best --scenarios paper_2v2,paper_2v3,paper_2v4 --noise default,0.05,0.2,0.3 --strategies heuristic \
  --seeds $SEEDS --episodes 5000 --eval-episodes 100 "$@"
step "Fig. 4 at 15,000 episodes (30° beam), best recipe" \
  sweep --recipe best --scenarios paper_2v2 --strategies mappo_det,mappo --seeds $SEEDS --episodes 15000 \
  --eval-episodes 100 --results results/runs_15k "$@"
step "Fig. 4 at 15,000 episodes (30° beam), paper recipe" \
  sweep --scenarios paper_2v2 --strategies mappo,mappo_det --seeds $SEEDS --episodes 15000 \
  --eval-episodes 100 --results results/runs_15k "$@"
step "Best recipe at 2v3 / 2v4 to 15,000 episodes (5,000 leave it below heuristic_unowned at 2v4)" \
  sweep --recipe best --scenarios paper_2v3,paper_2v4 --strategies mappo_det,mappo --seeds $SEEDS --episodes 15000 \
  --eval-episodes 100 --results results/runs_15k "$@"
step "Fig. 7: best recipe at 2v3 / 2v4 for every p_m" \
  sweep --recipe best --scenarios paper_2v3,paper_2v4 --noise 0.05,0.2,0.3 --strategies mappo_det,mappo \
  --seeds $SEEDS --episodes 5000 --eval-episodes 100 "$@"
step "Figs. 5, 6: the paper recipe's strategies for every p_m (2v2)" \
  sweep --scenarios paper_2v2 --noise 0.05,0.2,0.3 --strategies mappo,mappo_det,ippo,nopf --seeds $SEEDS \
  --episodes 5000 --eval-episodes 100 "$@"
step "Fig. 4: the paper recipe at beams 15° and 45°" \
  sweep --scenarios paper_2v2_beam15,paper_2v2_beam45 --strategies mappo,mappo_det --seeds $SEEDS \
  --episodes 5000 --eval-episodes 100 "$@"
step "Fig. 7: the paper recipe at 2v3 / 2v4 for every p_m" \
  sweep --scenarios paper_2v3,paper_2v4 --noise default,0.05,0.2,0.3 --strategies mappo,mappo_det \
  --seeds $SEEDS --episodes 5000 --eval-episodes 100 "$@"
step "Ablation (2v2, p_m 0.1): every row" \
  ablate --results results/ablation_5000 --seeds $SEEDS --episodes 5000 --eval-episodes 100 "$@"
