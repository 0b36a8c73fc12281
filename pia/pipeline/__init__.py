"""The PIA-MBRL pipeline (Algorithm 1): buffer (A), pretrain (B), finetune (C), eval, report."""
