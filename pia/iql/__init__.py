"""IQL (Kostrikov et al. 2021) as the paper ran it: App. G.2, Table 16; reference/iql.md."""
