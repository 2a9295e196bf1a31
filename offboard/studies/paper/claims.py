"""The paper's reported figures (FACTS.md section 1, quoted) and the paper's missions."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

MISSIONS_DIR = Path(__file__).resolve().parents[3] / "missions"
PAPER_MISSIONS = ("fig07", "fig08", "fig09", "fig10", "fig11", "fig12", "fig13", "fig14")
FIGURE_TITLES = {
    "fig07": "Fig. 7: free and controlled swing after pokes, one vehicle",
    "fig08": "Fig. 8: waypoint steps (1, 1) -> (-1, -1) -> (1, 1) m, free and controlled, "
             "one vehicle",
    "fig09": "Fig. 9: the load on a 1 m circle at 1.25 rad/s, one vehicle",
    "fig10": "Fig. 10: free swing after pokes, two vehicles",
    "fig11": "Fig. 11: cooperative swing control after pokes, two vehicles",
    "fig12": "Fig. 12: waypoint steps with free swing, two vehicles",
    "fig13": "Fig. 13: waypoint steps with swing control, two vehicles",
    "fig14": "Fig. 14: cooperative circle, 1 m at 0.75 rad/s, two vehicles",
}
EQUAL_SHARE_TOLERANCE = 0.02  # |share - 1/n| below this: "equal"
RADIUS_TOLERANCE = 0.05  # flown radius within 5 % of the paper's: "tracked"


# =============================================================================================
# The paper's numbers (FACTS.md section 1)
# =============================================================================================


@dataclass(frozen=True)
class Claim:
    """One of the paper's reported figures, quoted from FACTS.md section 1.

    facts_item / facts_value: the table row's item and (a fragment of) its value, verbatim.
    kind: "settle" (s; lo-hi a range, lo only = "more than lo"), "circle" (radius, m) or
    "share" (each vehicle's tension share). group: the ``derived.summary`` entry compared.
    """

    figure: str
    label: str
    facts_item: str
    facts_value: str
    kind: str
    group: str
    lo: float
    hi: Optional[float] = None

    @property
    def reference(self) -> float:
        """The value ratios are taken against: a range's middle, a bound itself."""
        return self.lo if self.hi is None else 0.5 * (self.lo + self.hi)

    @property
    def text(self) -> str:
        return f"{self.facts_item}: {self.facts_value}"


CLAIMS: tuple[Claim, ...] = (
    Claim("fig07", "free swing, 1 quad", "free swing, 1 quad", "more than 8 s to die out",
          "settle", "pokes_free", 8.0),
    Claim("fig07", "swing control, 1 quad", "swing control on, 1 quad",
          "load at rest in 4-5 s after a manual poke", "settle", "pokes_controlled", 4.0, 5.0),
    Claim("fig08", "waypoint, free, 1 quad", "waypoint (1,1) m to (-1,-1) m and back, 1 quad",
          "free: oscillation over 10 s", "settle", "steps_free", 10.0),
    Claim("fig08", "waypoint, controlled, 1 quad",
          "waypoint (1,1) m to (-1,-1) m and back, 1 quad", "controlled: 4-5 s", "settle",
          "steps_controlled", 4.0, 5.0),
    Claim("fig09", "circle, 1 quad", "circle, 1 quad", "r = 1 m, omega = 1.25 rad/s",
          "circle", "circle", 1.0, 1.0),
    Claim("fig10", "free swing, 2 quads", "free swing, 2 quads", "10-15 s", "settle",
          "pokes_free", 10.0, 15.0),
    Claim("fig11", "swing control, 2 quads", "swing control on, 2 quads", "4-5 s", "settle",
          "pokes_controlled", 4.0, 5.0),
    Claim("fig12", "waypoint, free, 2 quads", "waypoint, 2 quads", "free: over 15 s", "settle",
          "steps_free", 15.0),
    Claim("fig13", "waypoint, controlled, 2 quads", "waypoint, 2 quads", "controlled: 2-3 s",
          "settle", "steps_controlled", 2.0, 3.0),
    Claim("fig14", "circle, 2 quads: load share", "circle, 2 quads",
          "r = 1 m, omega = 0.75 rad/s, equal load share claimed", "share", "circle", 0.5, 0.5),
)
