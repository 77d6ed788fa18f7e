# BenchMARL's MAPPO, QMIX and IPPO on the task and budget of deck_main_quick (small deck, no
# disturbance, 120k training frames a cell, 3 seeds), to sit beside EDPF-BDR's rows. About 1 min a
# cell at N = 2 on one core. Run it one N at a time; --resume skips the cells already done:
#   embodied sweep --conf-file experiments/deck_baselines_quick.yml --max-concurrent 1 --resume --only N=4
#   embodied report results/deck_baselines_quick
# Everything not set here comes from deck_baselines.yml, the full grid at 500k frames a cell with
# EDPF-BDR in it; this grid drops the edpf_bdr variant (its cells are deck_main_quick's).
name: deck_baselines_quick
extends: deck_baselines.yml
description: >-
  BenchMARL's MAPPO, QMIX and IPPO (zoo_configs/benchmarl.yml) on the deck, small deck, no
  disturbance, 120k training frames a cell (one frame = one step of one deck), the same task,
  budget, seeds and evaluation as deck_main_quick. The paper claims higher reward and clearly fewer
  collisions for EDPF-BDR, without numbers.
n_timesteps: 120000
grid:
  N:
    param: env_kwargs.num_agents
    values: [2, 4, 6, 8]
  algo:
    variants:
      mappo: {algo: mappo}
      qmix: {algo: qmix}
      ippo: {algo: ippo}
