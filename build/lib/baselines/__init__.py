"""The paper's baselines (Wu et al., RA-L 2024, Tables I-III), each readable end to end:

    bc.py            behaviour cloning: an MLP regressor on the diffusion student's demonstration windows (Table III)
    dagger.py        DAgger: the student rolls out, the experts relabel (Table III's DAgger-SE and DAgger-MoE)
    ppo_variants.py  PPO-Sum, PPO-OS, Ours-SE, Ours-MoEF and Table I's "sub" clusters: thin entries to ppo_expert.py
"""
