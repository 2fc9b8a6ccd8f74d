"""What every package shares and so lives below them all: the error tree (`ground.errors`) and the
registry row (`ground.registry`). It imports nothing first-party."""
