"""The privileged teacher and its world, in wings (see README "Architecture"):

``cbf`` (the teacher's mathematics) < ``world`` (the Drake-hosted world) < ``nominal`` (navigation
policies) < ``dataset`` / ``baselines`` (distillation datasets; visual-CBF baselines).
The shared small pieces every wing may import sit at this root: ``config`` (frozen-dataclass loading),
``seeds`` (trial-seed namespaces), ``progress``, ``parallel`` (the Ray session), ``provenance`` (file
hashes), ``limits`` (the robot's bounds and its realisable action box), ``observation`` (what the student sees and what only the teacher
sees) and ``policy`` (the nominal-policy, safety-filter and filter-source interfaces). The ground floor of the
house: it imports no other package of this project (not ``student_edge``, ``export``, ``reconstruct`` nor the
application ``dcbf`` above them all). The layering is a contract that import-linter checks (``[tool.importlinter]``
in pyproject.toml)."""
