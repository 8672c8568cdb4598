"""A live server for the tests that need one: the app under uvicorn on a free loopback port, in a thread.
Tests take it through the `live_server` fixture (tests/conftest.py), which marks them `server`."""

import socket
import threading
import time

import uvicorn

from service.app import create_app
from service.server import uvicorn_config
from service.settings import DEFAULT_BUNDLE, Settings


class Server:
    """The app under uvicorn on a free loopback port, in a thread; `app` gives the test its batcher."""

    def __init__(self, **settings):
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            self.port = probe.getsockname()[1]
        self.settings = Settings(bundle=DEFAULT_BUNDLE, **settings)
        self.app = create_app(self.settings)
        self.server = uvicorn.Server(
            uvicorn_config(self.app, self.settings, "127.0.0.1", self.port, log_level="warning")
        )
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self):
        self.thread.start()
        deadline = time.monotonic() + 60
        while not self.server.started:
            assert time.monotonic() < deadline, "the server did not start"
            time.sleep(0.05)
        return self

    def __exit__(self, *exc):
        self.server.should_exit = True
        self.thread.join(timeout=30)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def admission(self):
        return self.app.state.service.admission

    def wait_until_idle(self, seconds: float) -> bool:
        return eventually(lambda: self.admission.in_flight() == 0, seconds)


def eventually(condition, seconds: float) -> bool:
    """Whether `condition()` holds within `seconds`: every wait in these tests has a deadline, so a
    request that was refused or lost fails its test instead of hanging the suite."""
    deadline = time.monotonic() + seconds
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.02)
    return condition()
