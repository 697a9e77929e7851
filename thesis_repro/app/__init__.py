"""The command line, the notebook runner, figures, the validation report, the book and the benchmarks summary."""
