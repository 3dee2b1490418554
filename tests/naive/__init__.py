"""Slow, plain implementations that the library's kernels are tested against, one module per
stage (stumpy's tests/naive.py is the model). They share nothing with the code they check but the format's
constants."""
