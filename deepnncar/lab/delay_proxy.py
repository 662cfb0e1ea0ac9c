"""A TCP forwarder that delays every byte by a fixed time in each direction: a stand-in for the WiFi latency to a
fog device, on loopback (tests and scripts/bench_offload.py). CurveZMQ passes through untouched (bytes only).

`python -m deepnncar.lab.delay_proxy --listen 5581 --target 5571 --delay-ms 30` forwards 5581 -> 5571 and
5582 -> 5572 (a fog device's RL and control ports).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import threading


class DelayProxy:
    """Forwards 127.0.0.1:listen_port + i to target_host:target_port + i (i < ports), each chunk `delay_s` late."""

    def __init__(
        self, listen_port: int, target_port: int, delay_s: float, ports: int = 2, target_host: str = "127.0.0.1"
    ) -> None:
        self.listen_port = listen_port
        self.target_port = target_port
        self.target_host = target_host
        self.delay_s = delay_s
        self.ports = ports
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="delay-proxy", daemon=True)
        self._servers: list[asyncio.base_events.Server] = []

    def start(self) -> DelayProxy:
        self._thread.start()
        for i in range(self.ports):
            fut = asyncio.run_coroutine_threadsafe(self._serve(self.listen_port + i, self.target_port + i), self._loop)
            self._servers.append(fut.result(timeout=5))
        return self

    async def _serve(self, port: int, target_port: int) -> asyncio.base_events.Server:
        async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            try:
                up_reader, up_writer = await asyncio.open_connection(self.target_host, target_port)
            except OSError:
                writer.close()
                return
            await asyncio.gather(self._pump(reader, up_writer), self._pump(up_reader, writer))

        return await asyncio.start_server(handle, "127.0.0.1", port)

    async def _pump(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        loop = asyncio.get_running_loop()
        try:
            while data := await reader.read(65536):
                loop.call_later(self.delay_s, self._write, writer, data)  # FIFO: same delay, increasing times
        except (ConnectionError, OSError):
            pass
        loop.call_later(self.delay_s, self._close, writer)

    @staticmethod
    def _write(writer: asyncio.StreamWriter, data: bytes) -> None:
        if not writer.is_closing():
            writer.write(data)

    @staticmethod
    def _close(writer: asyncio.StreamWriter) -> None:
        with contextlib.suppress(Exception):
            writer.close()

    def stop(self) -> None:
        async def shutdown() -> None:
            for server in self._servers:
                server.close()

        with contextlib.suppress(Exception):
            asyncio.run_coroutine_threadsafe(shutdown(), self._loop).result(timeout=2)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=2)


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m deepnncar.lab.delay_proxy")
    parser.add_argument("--listen", type=int, required=True)
    parser.add_argument("--target", type=int, required=True)
    parser.add_argument("--delay-ms", type=float, required=True, help="one-way delay, ms")
    parser.add_argument("--ports", type=int, default=2)
    args = parser.parse_args()
    proxy = DelayProxy(args.listen, args.target, args.delay_ms / 1000.0, args.ports).start()
    print(f"delaying 127.0.0.1:{args.listen}+ -> {args.target}+ by {args.delay_ms} ms each way", flush=True)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        proxy.stop()


if __name__ == "__main__":
    main()
