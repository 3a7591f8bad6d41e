"""The status panel's rows about tissue (issue 22): the scope's distance to the nearest tissue, what
the clearance does about it, and the no-go regions in force. Words for people, from the loop's
reading (hisar.control.clearance.ClearanceReading); the same words the monitor's overlay uses.
"""

from __future__ import annotations

from hisar.control.clearance import ClearanceReading
from hisar.nogo import NoGoRegion


def tissue_distance_text(tissue: ClearanceReading | None) -> str:
    """ "10.4 mm to the bowel": the scope's nearest tissue, or "" without a tissue clearance."""
    if tissue is None or tissue.distance is None:
        return ""
    return f"{tissue.distance * 1e3:.1f} mm to the {tissue.tissue}"


def region_text(region: NoGoRegion, number: int) -> str:
    """ "sphere 1: 20 mm about (−12, 425, −930) mm", in {b}."""
    x, y, z = (round(v * 1e3) for v in region.centre)
    if region.shape == "sphere":
        size = f"{region.size[0] * 1e3:.0f} mm"
    else:
        size = "±(" + ", ".join(f"{h * 1e3:.0f}" for h in region.size) + ") mm"
    return f"{region.shape} {number}: {size} about ({x}, {y}, {z}) mm"


def clearance_rows(tissue: ClearanceReading | None) -> list[str]:
    """The rows of the status table: the distance (and which part of the scope is nearest, and the
    clearance kept), the clearance's status when it slows or holds the motion, the no-go regions."""
    if tissue is None:
        return []
    rows = []
    distance = tissue_distance_text(tissue)
    if distance:
        kept = f", keeps {tissue.clearance * 1e3:.0f} mm" if tissue.clearance is not None else ""
        rows.append(f"| tissue | {distance} (the {tissue.part}{kept}) |")
    if tissue.status:
        rows.append(f"| clearance | **{tissue.status}** |")
    if tissue.regions:
        regions = " · ".join(region_text(r, i) for i, r in enumerate(tissue.regions, start=1))
        rows.append(f"| no-go regions | {regions} |")
    return rows
