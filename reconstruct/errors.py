"""The error a reconstruction raises when the input cannot give a twin; its message names the cause and the remedy."""


class ReconstructionError(RuntimeError):
    """The video (or a stage's input) cannot be reconstructed; the message says why and what to try."""


class LowQualityError(ReconstructionError):
    """A twin was built but failed a quality gate; the message lists each failed check, its cause and a remedy."""
