"""The application: what sits above the four stages and composes them. The ``dcbf`` console script (``cli``: one
table of sub-commands), one module per sub-command (``commands``: arguments and printing) and closed-loop
evaluation (``evaluation``: the filter registry, exported ONNX filters in the world, the seeded trials and their
metrics, ``dcbf distill`` and ``dcbf demo``), in that order top to bottom. It may import every stage below it
(``export``, ``student_edge``, ``reconstruct``, ``teacher_drake``); no stage imports it (an import-linter contract,
``[tool.importlinter]`` in pyproject.toml)."""
