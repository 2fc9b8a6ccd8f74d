"""rig's version, at the layer every package may import (the top package `rig` re-exports it)."""

VERSION = "0.1.0"
