"""What every FEA reader returns: `NodalData`, one trial's nodal fields keyed by instance + label.

Lengths are metres; nodes sort by (instance, label), so `smnet_cli.ingest` never needs to know
which tool wrote a file. The reader registry (`registry`) and every reader build on this module.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

LABEL_BITS = 40  # node key = instance_index << 40 | label (Abaqus labels stay far below 2**40)
# Past this magnitude a nodal value is no length in any unit (and overflows float32 storage):
# readers refuse it, naming the node, rather than storing inf
MAX_ABS = 1e30


@dataclass
class NodalData:
    """One trial's nodal fields. Nodes are sorted by (instance, label); lengths in metres."""

    path: str
    instances: list[str]  # instance names; `inst_index` indexes this list
    inst_index: np.ndarray  # (n,) int32
    labels: np.ndarray  # (n,) int64
    u: np.ndarray | None = None  # (n, 3) displacement
    coord: np.ndarray | None = None  # (n, 3) current (deformed) coordinates
    rest: np.ndarray | None = None  # (n, 3) undeformed coordinates stated by the file itself
    frame: str = ""  # which step/frame/solution was taken, in words
    unit: str = ""  # where the length unit came from ("file: mm", "--length-unit mm", ...)
    warnings: list[str] = field(default_factory=list)
    footer: bool = False  # the file's last table ends in a footer (Abaqus: Minimum/.../Total)

    @property
    def n_nodes(self) -> int:
        return int(self.labels.shape[0])

    def node_name(self, i: int) -> str:
        inst = self.instances[int(self.inst_index[i])]
        return f"{inst}.{int(self.labels[i])}" if inst else str(int(self.labels[i]))


def node_keys(inst_index: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """(n,) int64 keys that sort like (instance, label)."""
    return (inst_index.astype(np.int64) << LABEL_BITS) | labels.astype(np.int64)


def check_values(nd: NodalData) -> None:
    """Refuse NaN, inf or absurd magnitudes in any field, naming the first node (readers that
    know line numbers check earlier and name the line)."""
    from smnet_cli.errors import ReadError

    for what in ("u", "coord", "rest"):
        v = getattr(nd, what)
        if v is None:
            continue
        ok = (np.abs(v) <= MAX_ABS).all(axis=1)  # NaN compares False
        if not ok.all():
            i = int(np.flatnonzero(~ok)[0])
            label = {
                "u": "the displacement",
                "coord": "the coordinates",
                "rest": "the rest position",
            }
            raise ReadError(
                f"node {nd.node_name(i)}: {label[what]} {v[i].tolist()} is not a finite length "
                f"(NaN, inf or beyond {MAX_ABS:.0e})",
                nd.path,
                hint="a diverged solution or a corrupt export; --skip-bad leaves the trial out",
            )
