"""The command lines: ``kermitbot`` (``main``) and ``analysis`` (``analysis``)."""
