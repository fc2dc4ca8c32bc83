"""logproc: 6-DoF relocalization of robot recordings against a map from an earlier recording."""

__version__ = "0.1.0"
