"""What every layer may use and none owns: input checks with one-line messages, varints, BLAS
kept on one thread where floats decide bytes, and the process's memory tuning. Imports nothing
else of the package but ``errors``."""
