"""Where the tests find the repository (the Rust sources they compare with, the binaries, the
examples). The client package itself, `skillctl`, is installed (`pip install proto/python`)."""

from pathlib import Path

#: The repository's root.
REPO = Path(__file__).resolve().parents[2]
