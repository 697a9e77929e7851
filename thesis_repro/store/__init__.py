"""Results on disk: records with provenance, cached values, the sweep engine, foreign packing formats."""
