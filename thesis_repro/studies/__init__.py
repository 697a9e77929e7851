"""One module per thesis chapter or appendix: its parameters per scale and the units a sweep runs (no plotting, no files)."""
