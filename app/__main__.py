"""``python -m app`` is the ``kermitbot`` command."""

from app.cli import main

raise SystemExit(main())
