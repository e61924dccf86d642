"""``python -m app``: the same as the ``tflex`` command."""

from app.cli import main

raise SystemExit(main())
