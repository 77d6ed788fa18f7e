# The paper's main table (success vs D_target x N, no disturbance) at a reduced budget that one CPU
# core can afford row by row: 120k training frames a cell (~3.5 min at N = 2, ~5 min at N = 4 on
# one core of this 2-core machine), 7 D_target variants x 3 seeds per N. Run it one N at a time;
# --resume skips the cells already done:
#   embodied sweep --conf-file experiments/deck_main_quick.yml --max-concurrent 1 --resume --only N=6
#   embodied report results/deck_main_quick
# Everything not set here comes from deck_main.yml (extends), the same grid at 500k frames a cell
# (~1.4 days of one core).
name: deck_main_quick
extends: deck_main.yml
description: >-
  Task success rate (%), mean cumulative reward and collisions of EDPF-BDR vs D_target and N on
  the small deck, no disturbance, at a reduced budget of 120k frames a cell (the EDPF-BDR paper's
  main table). Every cell has the same training budget; "unconstrained" is diversity_control:
  unconstrained (lambda fixed at 1, no diversity loss).
n_timesteps: 120000
