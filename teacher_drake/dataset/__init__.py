"""Distillation datasets: collection (``collect``), augmentation (``augment``) and the on-disk store (``store``).

``store`` is the reader the student's training and the export import; it needs only
numpy and zarr (no Drake, no torch). ``collect`` runs the world and the teacher;
``augment`` relabels offline with the teacher alone. The wing may import the nominal policies, the world,
the teacher's mathematics and the shared root modules below it, never the baselines or ``reconstruct`` beside it
nor anything above it.
"""
