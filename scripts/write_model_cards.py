"""(Re)generate the model card (README.md) of every version in a registry (default: the bundled one).

    python scripts/write_model_cards.py [REGISTRY_ROOT]

The registry writes a card whenever it publishes; this script refreshes the cards of versions published
before cards existed, or after the card format changed. It reads the manifests and writes only README.md.
"""

from __future__ import annotations

import sys

from hide.cards import write_cards
from hide.store import default_root

if __name__ == "__main__":
    root = sys.argv[1] if len(sys.argv) > 1 else default_root()
    written = write_cards(root)
    print(f"{len(written)} model cards written under {root}")
