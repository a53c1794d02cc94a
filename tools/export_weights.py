#!/usr/bin/env python3
"""Export trained models to models/*.safetensors (see agpt.learning.export for the subcommands)."""

from agpt.cli.export import main

if __name__ == "__main__":
    raise SystemExit(main())
