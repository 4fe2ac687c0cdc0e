"""The tools' tests run a server in-process like the app's tests: the same fixtures."""

from tests.app.conftest import client, settings

__all__ = ["client", "settings"]
