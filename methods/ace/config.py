"""ACE's own profile fields (the shared ones, image height to pose solver, are the common profile's).

ACE is the shared SCR core with one buffer fill and one training run, so what is ACE's alone is
how long that run is. The key stays ``epochs``, the name suites and stored configurations use.
"""

from __future__ import annotations

from scrbench.methods.profiles import ProfileField, declare_fields

FAMILY = "ace"

# cpu: chosen by measurement on kitti_seq1 (38 mapping frames, about 4 min on 2 idle cores): the
# iteration count is what buys accuracy (the head underfits below ~2k steps): 100 epochs (5800
# steps) gave a mean query error of 94 cm against 107 cm at 50 epochs. quick: ~580 steps of a
# 128-wide head on the embedded demo's 60 frames.
FIELDS = declare_fields(
    FAMILY,
    ProfileField("epochs", 16, cpu=100, quick=20, low=1, high=10**5, key="epochs",
                 doc="passes over the buffer (ACE)"),
)
