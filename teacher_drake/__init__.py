"""The privileged teacher (CasADi DP-CBF, exact CBF-QP) and its Drake-hosted world."""
