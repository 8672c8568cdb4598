"""A load-test kit (locust): game backends and web frontends calling a FreeMotion deployment.

    locust -f tools/locustfile.py --host http://127.0.0.1:8000                      # the web UI on :8089
    locust -f tools/locustfile.py --host URL --headless -u 16 -r 4 -t 2m --csv run  # a report to run_*.csv

The request mix, by weight: one-person JSON motions (most of a game backend's calls), two-person
JSON, two-person GLB files, one-person BVH files, a one-person motion with a pelvis target, and the
capabilities look-up a client makes at start-up. Clips are the service's default 4 s; seeds are drawn
so that no two requests are the same work.

A 429 (the queue or the key's slots are full) is the service protecting its latency at saturation: it
is reported as a failure named "429 busy" so its count shows, and the user then waits the Retry-After
the server sent, as a well-behaved client does. Any 5xx is a real failure. FREEMOTION_API_KEY, where
the deployment wants a key, is sent on every request.
"""

import os
import random

import gevent
from locust import HttpUser, between, task

MAX_BACKOFF = 10.0  # seconds: the longest Retry-After a user honours before trying again


class MotionUser(HttpUser):
    wait_time = between(0.2, 1.0)

    def on_start(self):
        key = os.environ.get("FREEMOTION_API_KEY")
        if key:
            self.client.headers["X-API-Key"] = key
        self.client.get("/v1/capabilities", name="capabilities")

    def motion(self, name: str, **body):
        body = {"seed": random.randrange(2**31), **body}
        with self.client.post("/v1/motions", json=body, name=name, catch_response=True) as response:
            if response.status_code == 429:
                response.failure("429 busy")
                self.wait_retry_after(response)
            elif response.status_code != 200:
                response.failure(f"{response.status_code}: {response.text[:200]}")
            elif body.get("format", "json") == "json" and len(response.json()["persons"]) != body.get("persons", 1):
                response.failure("wrong number of persons in the response")

    @staticmethod
    def wait_retry_after(response):
        try:
            delay = float(response.headers.get("Retry-After", 1))
        except ValueError:
            delay = 1.0
        gevent.sleep(min(delay, MAX_BACKOFF))  # locust's users are greenlets: this blocks only this one

    @task(6)
    def one_person(self):
        self.motion(
            "1 person json",
            text=random.choice(["a person walks forward", "a person jumps", "someone waves with the right hand"]),
        )

    @task(3)
    def two_persons(self):
        self.motion("2 persons json", text="two people shake hands", persons=2)

    @task(1)
    def two_persons_glb(self):
        self.motion("2 persons glb", text="two friends hug", persons=2, format="glb")

    @task(1)
    def one_person_bvh(self):
        self.motion("1 person bvh", text="a person runs forward", format="bvh")

    @task(1)
    def pelvis_target(self):
        self.motion(
            "1 person + target",
            text="a person walks to a spot",
            targets=[{"person": 0, "joint": "pelvis", "time": 3.5, "position": [1.0, 0.93, 2.5]}],
        )

    @task(1)
    def capabilities(self):
        self.client.get("/v1/capabilities", name="capabilities")
