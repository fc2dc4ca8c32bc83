"""The pipeline stages: enhance, features, matching, retrieve, mapping, global match, temporal, refine."""
