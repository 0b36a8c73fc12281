"""FOWM (Feng et al. 2023; TD-MPC v1 + IQL/AWR + uncertainty-penalised planning) as the paper
ran it: App. G.3, Table 17; reference/fowm.md."""
