"""How a run ended, written into its log and read back, even from a log whose writer died.

A run writes one `outcome` metadata record and an /events entry when it ends: complete,
interrupted (with the signal) or aborted (with the reason: a driver fault, an exception, a camera
that stopped). Metadata records go into the data section as they are written, so a log cut short
after its run ended still holds them. Reading back: the record if there is one; else a log without
a footer ends where its process died (cut short); else the log predates outcomes or is not rig's
(not recorded, which says nothing against the data).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

COMPLETE, INTERRUPTED, ABORTED = "complete", "interrupted", "aborted"
CUT_SHORT, NOT_RECORDED = "cut short", "not recorded"


@dataclass(frozen=True)
class Outcome:
    """status: one of the five above; reason: one line (empty when complete); t_s: run time at the
    end, when known; signal: the signal's name of an interrupted run."""

    status: str
    reason: str = ""
    signal: str = ""
    t_s: float | None = None
    profile_t_s: float | None = None

    @property
    def finished(self) -> bool:
        """The run went to the end of its profile (or the log does not say otherwise)."""
        return self.status in (COMPLETE, NOT_RECORDED)

    def line(self) -> str:
        """One line for a terminal or a page, e.g. 'interrupted (SIGINT) at profile t=4.02 s'."""
        text = self.status
        if self.signal:
            text += f" ({self.signal})"
        if self.profile_t_s is not None:
            text += f" at profile t={self.profile_t_s:.2f} s"
        if self.reason:
            text += f": {self.reason}"
        return text

    def verdict_reason(self) -> tuple[str, str] | None:
        """(code, text) of a run that did not finish, for rig.core.verdict; None when it did."""
        if self.finished:
            return None
        code = self.status.replace(" ", "_")
        return code, ("log cut short: " + self.reason if self.status == CUT_SHORT else f"run {self.line()}")

    def as_dict(self) -> dict:
        return {"status": self.status, "reason": self.reason, "signal": self.signal, "t_s": self.t_s,
                "profile_t_s": self.profile_t_s}


def record(outcome: Outcome, frames: int, dropped: int) -> dict:
    """The `outcome` metadata record's values (non-finite times left out: the record is strict)."""
    values: dict = {"status": outcome.status, "reason": outcome.reason, "signal": outcome.signal,
                    "frames": int(frames), "dropped": int(dropped)}
    for key in ("t_s", "profile_t_s"):
        value = getattr(outcome, key)
        if value is not None and math.isfinite(value):
            values[key] = round(float(value), 9)
    return values


def read(metadata: dict, complete: bool) -> Outcome:
    """The outcome of a log from its metadata and whether its footer was found."""
    values = metadata.get("outcome")
    if isinstance(values, dict) and values.get("status") in (COMPLETE, INTERRUPTED, ABORTED):
        def number(key: str) -> float | None:
            v = values.get(key)
            return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None

        return Outcome(str(values["status"]), str(values.get("reason", "")), str(values.get("signal", "")),
                       number("t_s"), number("profile_t_s"))
    if not complete:
        return Outcome(CUT_SHORT, "no outcome record and no footer: the writing process died mid-run")
    return Outcome(NOT_RECORDED)


def logged_verdict(meta: dict, outcome: Outcome) -> "Verdict | None":
    """The run's own verdict from its `verdict` record (a flat rig.core.verdict record); a run
    that did not finish has none, and its outcome is the reason. None: the log does not say (rig
    analyze judges it). `rig info`, the catalogue and `rig.open(log).verdict` all read it here."""
    from rig.core.verdict import Reason, Verdict

    reason = outcome.verdict_reason()
    if reason is not None:
        return Verdict((Reason(*reason),))
    values = meta.get("verdict")
    return Verdict.from_dict(values) if isinstance(values, dict) else None
