"""EGFS's own profile fields: its schedule in rounds, the loss weight, the prompt share and which
expander grows the masks. Their keys are the flat names suites and stored configurations used
before EGFS owned its fields (``egfs_epochs``, ``mask_expander``); ``egfs.tau`` and the other
dotted names reach them too. Method switches that are not a setting of the paper (mask source,
confidence quantiles) are ``EgfsConfig`` fields, per registered variant, not profile fields.
"""

from __future__ import annotations

from scrbench.methods.profiles import ProfileField, declare_fields

FAMILY = "egfs"

FIELDS = declare_fields(
    FAMILY,
    # cpu: about the paper's EGFS:ACE epoch ratio (20:16 against 120:100), in its four rounds;
    # quick: as many epochs as ACE's, in the paper's four rounds.
    ProfileField("epochs", 20, cpu=120, quick=20, low=1, high=10**5, key="egfs_epochs",
                 doc="EGFS epochs in all"),
    ProfileField("round_epochs", 5, cpu=30, quick=5, low=1, high=10**5, key="egfs_round_epochs",
                 doc="epochs per round (masks refresh after each)"),
    ProfileField("alpha", 10.0, low=0.0, high=1e6, key="egfs_alpha",
                 doc="weight of the confidence terms of the loss"),
    ProfileField("tau", 0.10, low=1e-6, high=1.0, key="egfs_prompt_fraction",
                 doc="share of an image's cells that become point prompts"),
    # The CPU profiles take the weight-free expander: SAM's weights are not downloadable at run time,
    # and a CPU mask step must stay well under a second per image. Resolved into EgfsConfig (with
    # the SAM files' content hash), which is hashed instead.
    ProfileField("expander", "sam-onnx", cpu="segments", quick="segments", hashed=False, key="mask_expander",
                 doc="EGFS's mask expander: sam-onnx (SCRBENCH_SAM_ENCODER / SCRBENCH_SAM_DECODER), segments, "
                     "points, or a plugin's"),
)
