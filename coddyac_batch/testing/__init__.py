"""Generated animations and test helpers shipped with the package: the built-in sample
(``coddyac sample``), polygon meshes, Hypothesis strategies (which need hypothesis, the test
extra) and archive comparisons. A package, so that a wheel install carries it."""
