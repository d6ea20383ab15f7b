"""WR and PMC (docs/model.md Sec. 10) over finished episodes, for the examples."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Metrics:
    """WR and PMC over finished episodes."""

    episodes: int = 0
    destroyed: int = 0
    located: int = 0
    outcomes: dict[str, int] = field(default_factory=dict)

    def add(self, final_info: dict) -> None:
        """Count one finished episode from the info of its last step."""
        self.episodes += 1
        outcome = str(final_info["outcome"])
        self.outcomes[outcome] = self.outcomes.get(outcome, 0) + 1
        if outcome == "destroyed":
            self.destroyed += 1
        # PMC: the radar detected the target on at least one step, or the UCAV destroyed it.
        if outcome == "destroyed" or int(final_info["detection_steps"]) > 0:
            self.located += 1

    @property
    def wr(self) -> float:
        return 100.0 * self.destroyed / max(self.episodes, 1)

    @property
    def pmc(self) -> float:
        return 100.0 * self.located / max(self.episodes, 1)

    def line(self) -> str:
        return f"episodes={self.episodes} WR={self.wr:.2f}% PMC={self.pmc:.2f}% outcomes={self.outcomes}"
