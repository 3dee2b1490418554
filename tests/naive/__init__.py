"""Slow, plain implementations that the library's kernels are tested against, one module per
stage (stumpy's tests/naive.py is the model). They import nothing of the code they check."""
