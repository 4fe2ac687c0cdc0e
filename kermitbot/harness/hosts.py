"""Hosts of a test's own on one machine: network namespaces joined by a bridge, each with
its own address, so that what crosses a network between a proxy, server processes and a
database really does (made and removed as root with iproute2)."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass

PREFIX = "kbt-"
"""Every namespace and link made here is named so, and is removed at the next start if a
killed run left it behind."""
BRIDGE = f"{PREFIX}br"


def ip(*arguments: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *arguments], capture_output=True, text=True, check=check)


@dataclass(frozen=True)
class Host:
    name: str
    address: str

    @property
    def namespace(self) -> str:
        return f"{PREFIX}{self.name}"

    @property
    def launcher(self) -> tuple[str, ...]:
        """What a command is prefixed with to run on this host."""
        return ("ip", "netns", "exec", self.namespace)


def remove_leftovers() -> None:
    """Namespaces and links of an earlier run that did not clean up (killed mid-test)."""
    listed = ip("netns", "list", check=False).stdout.split()
    for namespace in (n for n in listed if n.startswith(PREFIX)):
        ip("netns", "delete", namespace, check=False)
    ip("link", "delete", BRIDGE, check=False)


@contextmanager
def hosts(addresses: Mapping[str, str], gateway: str = "10.0.0.1/24") -> Iterator[dict[str, Host]]:
    """One namespace per name, at its address in ``gateway``'s network, all on one bridge
    whose address (``gateway``) is this machine's own on that network."""
    remove_leftovers()
    prefix_length = gateway.split("/")[1]
    made: list[Host] = []
    try:
        ip("link", "add", BRIDGE, "type", "bridge")
        ip("addr", "add", gateway, "dev", BRIDGE)
        ip("link", "set", BRIDGE, "up")
        for name, address in addresses.items():
            host = Host(name, address)
            ip("netns", "add", host.namespace)
            made.append(host)
            outside = f"{host.namespace}-v"[:15]
            ip(
                "link",
                "add",
                outside,
                "type",
                "veth",
                "peer",
                "name",
                "eth0",
                "netns",
                host.namespace,
            )
            ip("link", "set", outside, "master", BRIDGE, "up")
            ip("-n", host.namespace, "addr", "add", f"{address}/{prefix_length}", "dev", "eth0")
            ip("-n", host.namespace, "link", "set", "eth0", "up")
            ip("-n", host.namespace, "link", "set", "lo", "up")
        yield {host.name: host for host in made}
    finally:
        for host in made:
            ip("netns", "delete", host.namespace, check=False)
        ip("link", "delete", BRIDGE, check=False)
