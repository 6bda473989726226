"""ACE and ACE ensembles (registered as ``ace``, ``ace-quad``)."""
