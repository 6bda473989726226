"""What a report leaves out unless asked (``scrbench report --html ... --show-paths``): absolute paths
and host names.

Why: a report is made to be shared (attached to an issue, published with a paper), and a store
records where things lay on the machine that ran them: the store's own path, each scene's folder,
the poses file an imported run was scored from, model files in tracebacks, and the machine's host
name. None of that helps a reader compare methods, and some of it names a person's home folder or an
internal machine. So by default every rendered page passes through ``hide_paths`` (an absolute path
keeps its last component: ``/home/ann/data/chess`` reads ``…/chess``), and host names become
``host-1``, ``host-2``, ... in the store's sorted order (runs of different machines stay told apart).
The data the report computes from (thumbnails found under a scene's folder, mask records) is not
changed: only what is shown.
"""

from __future__ import annotations

import re

import pandas as pd

#: An absolute POSIX path of two or more components, not part of a URL (``http://a/b``), a relative
#: path (``figures/a/b.svg``) or a word (``km/h``): it starts after a space, a quote, a bracket or ``=``.
_ABSOLUTE = re.compile(r"(?<![\w.:/~%+-])/(?:[^\s/<>\"'`:;,()\[\]{}]+/)+([^\s/<>\"'`:;,()\[\]{}]*)")


def hide_paths(text: str) -> str:
    """``text`` with each absolute path cut to ``…/<its last component>``."""
    return _ABSOLUTE.sub(lambda m: "…/" + m.group(1), text)


def host_aliases(*frames: pd.DataFrame) -> dict[str, str]:
    """``host-1``, ``host-2``, ... for the host names the frames' ``host`` columns hold (sorted)."""
    hosts = sorted({str(h) for df in frames if "host" in df.columns for h in df["host"].dropna()})
    return {host: f"host-{i}" for i, host in enumerate(hosts, start=1)}


def alias_hosts(aliases: dict[str, str], *frames: pd.DataFrame) -> None:
    """Replace each frame's host names by their aliases, in place."""
    for df in frames:
        if "host" in df.columns:
            df["host"] = df["host"].map(lambda h: aliases.get(str(h), h) if isinstance(h, str) else h)
