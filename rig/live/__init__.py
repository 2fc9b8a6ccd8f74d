"""Watching a run or a log live in Foxglove: a WebSocket server fed from the log's own messages.

The live path sits beside the experiment, never in it: the recorder hands each message it has
logged to the publisher's bounded queues (a deque append, nothing else, in the frame loop), and a
sender thread encodes overlays and quality figures and passes everything to the foxglove-sdk
server, whose per-client queues drop a slow client's oldest messages. Nothing here imports
foxglove until a server is started, so the command line stays light.
"""
