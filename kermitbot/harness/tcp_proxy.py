"""A small TCP proxy: one address in front of several servers, optionally a slow network.

Each new connection goes to the first backend that accepts it, as a reverse proxy with a
primary and a backup would route it; when a backend dies its open connections drop and
reconnections reach the next one.

With ``latency_s`` (and ``jitter_s``) every chunk read in either direction is delivered
``latency_s`` ± ``jitter_s`` (uniform) after it was read, as a home connection delays
packets; delivery keeps each direction's order, as TCP does, so a chunk delayed less than the
one before it waits for it.
"""

from __future__ import annotations

import asyncio
import contextlib
import random
import threading
from collections.abc import Iterator
from contextlib import contextmanager


class TcpProxy:
    def __init__(
        self,
        backend_ports: list[int],
        latency_s: float = 0.0,
        jitter_s: float = 0.0,
        seed: int = 0,
    ) -> None:
        if not 0 <= jitter_s <= latency_s:
            raise ValueError("jitter must be between 0 and the latency")
        self.backend_ports = backend_ports
        self.latency_s = latency_s
        self.jitter_s = jitter_s
        self.rng = random.Random(seed)
        self.loop = asyncio.new_event_loop()
        self.port = 0
        self.routed: list[int] = []  # the backend port of every connection, in order
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._server: asyncio.Server | None = None

    def start(self) -> int:
        self._thread.start()
        self._ready.wait(10)
        return self.port

    def stop(self) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(10)

    def _run(self) -> None:
        asyncio.set_event_loop(self.loop)
        self._server = self.loop.run_until_complete(
            asyncio.start_server(self._handle, "127.0.0.1", 0)
        )
        self.port = self._server.sockets[0].getsockname()[1]
        self._ready.set()
        self.loop.run_forever()
        self._server.close()
        pending = asyncio.all_tasks(self.loop)
        for task in pending:
            task.cancel()
        self.loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
        self.loop.run_until_complete(self._server.wait_closed())
        self.loop.close()

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        for port in self.backend_ports:
            try:
                up_reader, up_writer = await asyncio.open_connection("127.0.0.1", port)
            except OSError:
                continue
            self.routed.append(port)
            break
        else:
            writer.close()
            return
        await asyncio.gather(self._pipe(reader, up_writer), self._pipe(up_reader, writer))

    async def _pipe(self, source: asyncio.StreamReader, sink: asyncio.StreamWriter) -> None:
        if self.latency_s > 0:
            await self._delayed_pipe(source, sink)
            return
        try:
            while data := await source.read(65536):
                sink.write(data)
                await sink.drain()
        except (ConnectionError, OSError):
            pass
        finally:
            with contextlib.suppress(Exception):
                sink.close()

    async def _delayed_pipe(self, source: asyncio.StreamReader, sink: asyncio.StreamWriter) -> None:
        loop = asyncio.get_running_loop()
        in_flight: asyncio.Queue[tuple[float, bytes]] = asyncio.Queue()

        async def deliver() -> None:
            while True:
                due, data = await in_flight.get()
                if not data:
                    return
                await asyncio.sleep(max(0.0, due - loop.time()))
                sink.write(data)
                await sink.drain()

        delivering = asyncio.ensure_future(deliver())
        last_due = 0.0
        try:
            while data := await source.read(65536):
                delay = self.latency_s + self.rng.uniform(-self.jitter_s, self.jitter_s)
                last_due = max(last_due, loop.time() + delay)
                in_flight.put_nowait((last_due, data))
            in_flight.put_nowait((last_due, b""))
            await delivering
        except (ConnectionError, OSError):
            pass
        finally:
            delivering.cancel()
            with contextlib.suppress(Exception):
                sink.close()


@contextmanager
def tcp_proxy(
    backend_ports: list[int], latency_s: float = 0.0, jitter_s: float = 0.0, seed: int = 0
) -> Iterator[TcpProxy]:
    proxy = TcpProxy(backend_ports, latency_s, jitter_s, seed)
    proxy.start()
    try:
        yield proxy
    finally:
        proxy.stop()
