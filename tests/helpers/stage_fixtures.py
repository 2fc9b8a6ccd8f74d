"""A fixture helper the driver test folders share (a named module, not `conftest`)."""
from __future__ import annotations


def connected_stages(build):
    """Yields make(address, **kw) -> build(address, **kw), connected; every stage made is closed after."""
    stages = []

    def make(address: str, **kw):
        stage = build(address, **kw)
        stages.append(stage)  # before connect: a stage whose connect failed is closed too
        stage.connect()
        return stage

    yield make
    for stage in stages:
        stage.close()
