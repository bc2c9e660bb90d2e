"""PoseDiversityMeter: the hand-eye page's live meter of how varied the captured robot poses are.

    meter = PoseDiversityMeter()
    meter.set_diversity(core.calib.pose_diversity.assess(T_base_flange_list))   # or None

Shows an overall score bar (red / amber / green), the pose count, the largest rotation between
two poses, the spread of the relative-rotation axes, one bar per tool axis (rotation seen
about tool X, Y, Z against the 20 deg target) and, below, the one message that says what to do
next ("Rotate about the tool X axis by 20 deg or more."). The numbers come from
``core.calib.pose_diversity`` (this widget only displays them).
"""
from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QGridLayout, QLabel, QProgressBar, QVBoxLayout, QWidget

from core.calib import pose_diversity as pdv

GOOD, FAIR, BAD = "#2e9d4f", "#d49a00", "#c8372d"
NEUTRAL = "#aab4be"


def _bar(maximum: int = 100) -> QProgressBar:
    b = QProgressBar()
    b.setRange(0, maximum)
    b.setTextVisible(True)
    b.setFixedHeight(16)
    return b


def _colour(bar: QProgressBar, colour: str) -> None:
    bar.setStyleSheet(
        "QProgressBar { border: 1px solid #4a535d; border-radius: 3px; background: #262c33; color: white; "
        "text-align: center; font-size: 10px; } "
        f"QProgressBar::chunk {{ background: {colour}; border-radius: 2px; }}"
    )


class PoseDiversityMeter(QWidget):
    """See the module docstring."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("poseDiversityMeter")
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        title = QLabel("Pose diversity")
        title.setObjectName("panelTitle")
        lay.addWidget(title)
        self.score_bar = _bar()
        self.score_bar.setFixedHeight(22)
        lay.addWidget(self.score_bar)
        grid = QGridLayout()
        grid.setHorizontalSpacing(8)
        grid.setVerticalSpacing(3)
        self.rows: dict[str, tuple[QLabel, QProgressBar]] = {}
        names = [("poses", "Poses"), ("rotation", "Largest rotation"), ("spread", "Axis spread"),
                 ("X", "About tool X"), ("Y", "About tool Y"), ("Z", "About tool Z")]
        for r, (key, text) in enumerate(names):
            lab = QLabel(text)
            bar = _bar()
            grid.addWidget(lab, r, 0)
            grid.addWidget(bar, r, 1)
            self.rows[key] = (lab, bar)
        grid.setColumnStretch(1, 1)
        lay.addLayout(grid)
        self.hint_label = QLabel()
        self.hint_label.setObjectName("diversityHint")
        self.hint_label.setWordWrap(True)
        self.hint_label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        lay.addWidget(self.hint_label)
        self.diversity: pdv.PoseDiversity | None = None
        self.set_diversity(None)

    # ------------------------------------------------------------------ API
    @property
    def hint(self) -> str:
        return self.hint_label.text()

    def set_diversity(self, d: pdv.PoseDiversity | None) -> None:
        """Show a diversity assessment (None: nothing captured yet)."""
        self.diversity = d
        if d is None or d.n_poses == 0:
            self._set("score", self.score_bar, 0, "no poses yet", BAD)
            for key, (_, bar) in self.rows.items():
                self._set(key, bar, 0, "-", BAD)
            # Nothing done yet is not an error: a neutral hint, not a red one.
            self._hint(f"Capture the start pose, then follow the requested moves ({pdv.RECOMMENDED_POSES} or more poses).",
                       NEUTRAL)
            return
        colour = GOOD if d.ok else (BAD if d.degenerate else FAIR)
        self._set("score", self.score_bar, d.score, f"{d.score * 100:.0f} %", colour)
        self._ratio("poses", d.n_poses, pdv.RECOMMENDED_POSES, f"{d.n_poses} / {pdv.RECOMMENDED_POSES}", pdv.MIN_POSES)
        self._ratio("rotation", d.max_pair_angle_deg, 2 * pdv.TARGET_AXIS_RANGE_DEG, f"{d.max_pair_angle_deg:.0f} deg",
                    pdv.MIN_ROTATION_DEG)
        self._ratio("spread", d.axis_spread_deg, pdv.TARGET_AXIS_SPREAD_DEG, f"{d.axis_spread_deg:.0f} deg",
                    pdv.MIN_AXIS_SPREAD_DEG)
        for k, name in enumerate(pdv.AXIS_NAMES):
            v = float(d.axis_range_deg[k])
            self._ratio(name, v, pdv.TARGET_AXIS_RANGE_DEG, f"{v:.0f} / {pdv.TARGET_AXIS_RANGE_DEG:.0f} deg", 0.5)
        self._hint(d.hint, colour)

    # ------------------------------------------------------------------ helpers
    def _ratio(self, key: str, value: float, target: float, text: str, minimum: float) -> None:
        frac = max(0.0, min(1.0, value / target)) if target > 0 else 0.0
        colour = GOOD if value >= target else (BAD if value < minimum else FAIR)
        self._set(key, self.rows[key][1], frac, text, colour)

    def _set(self, key: str, bar: QProgressBar, frac: float, text: str, colour: str) -> None:
        bar.setValue(int(round(100 * frac)))
        bar.setFormat(text)
        bar.setProperty("state", {GOOD: "ok", FAIR: "warn", BAD: "error"}[colour])
        _colour(bar, colour)

    def _hint(self, text: str, colour: str) -> None:
        self.hint_label.setText(text)
        self.hint_label.setStyleSheet(f"QLabel {{ color: {colour}; font-weight: 600; }}")

    def bar_states(self) -> dict[str, str]:
        """State ("ok" / "warn" / "error") of every bar, for tests and screenshots."""
        out = {"score": str(self.score_bar.property("state"))}
        out.update({k: str(b.property("state")) for k, (_, b) in self.rows.items()})
        return out
