"""`rig info LOG [--verify]`: what a log holds, from its index; on its own so it loads only the
log reader, not the analysis."""
from __future__ import annotations


from rig.core.jsonable import dumps
from rig.log import outcome as outcomes
from rig.log.reader import LogReader
from rig.log.text import printable
from rig.run.capture import CaptureCounters


def cmd_info(args) -> int:
    """Topics, counts and metadata from the index. --verify reads every chunk as well, as the
    index cannot show a chunk gone bad: exit 1 if it finds damage (a finding about the log, like a
    failed check; exit 2 stays for input that is not a readable MCAP log). Names and values from
    the log are printed escaped (printable), so none can drive the terminal; --json is strict."""
    with LogReader(args.log) as reader:
        summary = reader.summary()
        meta = reader.metadata()
        # without --verify, what reading the summary and metadata found damaged
        losses = reader.verify() if args.verify else reader.losses
    code = 1 if args.verify and losses else 0
    outcome = outcomes.read(meta, bool(summary.get("complete", True)))
    verdict = outcomes.logged_verdict(meta, outcome)
    capture = meta.get("capture_path")  # a real-time run's capture counters (rig.run.capture)
    capture = CaptureCounters.from_dict(capture) if isinstance(capture, dict) else None
    if getattr(args, "quiet", False):
        return code
    if args.json:
        print(dumps({"summary": summary, "metadata": meta, "losses": losses, "outcome": outcome.as_dict(),
                     "capture": capture.as_dict() if capture is not None else None,
                     "verdict": verdict.as_dict() if verdict is not None else None}))
        return code
    print(printable(args.log))
    print(f"  duration {summary['duration']:.3f} s, {summary['messages']} messages"
          + ("" if summary.get("complete", True) else "  (file not finished cleanly: recovered by scanning)"))
    for topic in summary["topics"]:
        print(f"  {printable(topic['topic']):<22} {printable(topic['schema']):<28} {topic['count']:>7}")
    for name, values in meta.items():
        text = dumps(values)
        cut = not args.full and len(text) >= 160
        print(f"  [{printable(name)}] {text[:157] + '... (--full for all)' if cut else text}")
    for loss in losses:
        print(f"  note: {printable(loss)}")
    print(f"  outcome: {printable(outcome.line())}")
    if capture is not None:
        print(f"  capture: {capture.line()}")
    print(f"  verdict: {printable(verdict.line()) if verdict is not None else 'not recorded (rig analyze gives one)'}")
    if args.verify and not losses:
        print("  verified: every chunk and attachment read back intact")
    return code
