"""Conformance vectors (data only), installed as ``dsqn_sdk.conformance_vectors``; see manifest.json."""
