"""The teacher's mathematics: the unicycle model (``dynamics``), the DP-CBF barriers written once in CasADi
with their Lie derivatives and margin gradients (``barriers``, compiled to batched numpy kernels by
``compiled``), the exact CBF-QP over the realisable action box (``qp``), what the teacher may perceive
(``perception``), the teacher itself (``teacher``) and the symbolic checks behind ``dcbf verify-barrier``
(``verification``). Pure numpy, CasADi and numba: no Drake, no files, no simulation; it imports only the
shared root modules (``limits``, ``observation``)."""
