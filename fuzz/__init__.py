"""Fuzzing of every decoder (issue 9): the targets (:mod:`fuzz.targets`), their seed corpus
(:mod:`fuzz.corpus`), byte mutations for Hypothesis (:mod:`fuzz.strategies`) and the atheris
runner (:mod:`fuzz.run_atheris`, ``make fuzz``). Not installed with the package: run from the
repository root."""
