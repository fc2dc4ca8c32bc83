"""The benchmark runner (``logproc bench``): configurations x bench cases -> one results
table. A driver above the pipelines, as the CLI and ``logproc.batch`` are; ``logproc.eval``
holds the metrics it scores with."""
