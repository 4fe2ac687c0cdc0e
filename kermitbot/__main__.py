"""``python -m kermitbot`` is the ``kermitbot`` command."""

from kermitbot.cli.main import main

raise SystemExit(main())
