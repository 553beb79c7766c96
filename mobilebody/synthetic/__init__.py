"""The synthetic gait lab: subjects with exact ground truth, markers with soft-tissue artefact, force plates."""

from .lab import SyntheticSession, clinical_to_rotation, generate, write_session
from .subject import SyntheticSubject, make_subject

__all__ = ["generate", "write_session", "SyntheticSession", "SyntheticSubject", "make_subject", "clinical_to_rotation"]
