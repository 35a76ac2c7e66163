"""Closed-loop evaluation: the filter registry by spec (``filters``, the one way every caller builds a
filter), exported ONNX filters run in the world through the robot runtime (``onnx_filter``), the seeded
closed-loop trials and their metrics (``closed_loop``), ``dcbf distill`` (``distill``: scene to checked
filter, DAgger rounds included) and ``dcbf demo`` (``demo``). The lowest wing of the
application, below the sub-commands and the CLI: it may import every stage (students, export, datasets, baselines,
nominal policies, the world), never ``dcbf.commands`` or ``dcbf.cli``."""
