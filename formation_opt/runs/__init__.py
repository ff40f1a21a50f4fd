"""One run end to end: runner, output files, figures, locking, warm-up and the cost estimate."""
