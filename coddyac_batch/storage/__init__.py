"""Where bytes go besides the archive itself: outputs written under a temporary name and renamed
into place (:mod:`.atomic`), fsspec locations and the retries of a failing storage
(:mod:`.remote`), and the scratches that carry coefficients and sampled trajectories from one
pass's tasks to the next (:mod:`.scratch`)."""
