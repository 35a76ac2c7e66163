"""Visual-CBF baselines from the published comparison, rebuilt on the exact scene geometry.

- ``safer_splat``: a SAFER-Splat-like second-order CBF-QP over ellipse primitives of the whole map
  (``ellipses``) and the human's true footprint, no velocity.
- ``nerf_cbf``: a NeRF-CBF-like sampling filter on depth images rendered at predicted states
  (``teacher_drake.world.depth_render``) with the human at its true position composited in.

Both are ``teacher_drake.policy.SafetyFilter``s, built by ``dcbf.evaluation.filters`` as
``safer-splat`` and ``nerf-cbf``. The wing may import the nominal policies, the world, the teacher's mathematics
and the shared root modules below it, never the datasets or ``reconstruct`` beside it nor anything above it.
"""
