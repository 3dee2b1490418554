"""Constants the partition's kernels and their wrapper share (a module of its own so that the
wrapper reads them without importing the kernels, and numba)."""

#: Largest search tag before the int32 stamps are cleared (a split uses tags ``tag .. tag + 3``).
MAX_TAG = 2 ** 31 - 8
