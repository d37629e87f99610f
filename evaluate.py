#!/usr/bin/env python
"""Evaluate trained or built-in policies: `python evaluate.py POLICY... --help` (see swarm_mj/eval_cli.py)."""

import sys

from swarm_mj.eval_cli import main

if __name__ == "__main__":
    sys.exit(main())
