"""`--live [HOST:]PORT` -> (host, port): loopback unless a host is named."""
from __future__ import annotations

from ground.errors import BadInput

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765


def parse_address(text: str | None) -> tuple[str, int]:
    """'8765' -> 127.0.0.1:8765, 'HOST:PORT' -> HOST:PORT, '[::1]:PORT' for IPv6, '' or None ->
    the default. A bare port never binds beyond loopback, so a lab network sees a run only when the
    user names an address for it. Port 0 lets the OS choose (the server reports which). Raises
    ValueError naming the value."""
    text = (text or "").strip()
    if not text:
        return DEFAULT_HOST, DEFAULT_PORT
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = DEFAULT_HOST, text
    elif host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if sep and not host:
        raise BadInput(f"--live {text!r}: empty host (use PORT alone for {DEFAULT_HOST}, or HOST:PORT)")
    try:
        port = int(port_text)
    except ValueError:
        raise BadInput(f"--live {text!r}: expected [HOST:]PORT, e.g. --live 8765 or --live 0.0.0.0:8765") from None
    if not 0 <= port <= 65535:
        raise BadInput(f"--live {text!r}: port must be 0..65535")
    return host, port
