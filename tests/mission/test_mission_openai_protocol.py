"""Protocol test of the `openai` planner backend: a real HTTP server on 127.0.0.1 speaking the
chat-completions format with recorded answers, including malformed answers, HTTP errors and timeouts."""

from __future__ import annotations

import base64
import json
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import numpy as np
import pytest

from mission.config import OpenAIConfig, PlannerConfig
from mission.grid import GridSpec
from mission.maps import Pose2D
from mission.planner import DecisionContext, OpenAIPlanner
from mission.render import png, render
from mission.targets import Track

SPEC = GridSpec.from_extent(-10, 10, -10, 10, 0.1)


def completion(content: str) -> dict[str, Any]:
    """A chat-completions reply as OpenAI-compatible servers send it."""
    return {
        "id": "chatcmpl-test",
        "object": "chat.completion",
        "created": 1,
        "model": "test-vlm",
        "choices": [{"index": 0, "finish_reason": "stop", "message": {"role": "assistant", "content": content}}],
        "usage": {"prompt_tokens": 10, "completion_tokens": 10, "total_tokens": 20},
    }


class Endpoint:
    def __init__(self) -> None:
        self.script: list[tuple[str, Any]] = []
        self.requests: list[tuple[str, dict[str, str], dict[str, Any]]] = []
        self.release = threading.Event()
        ep = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802 - http.server's name
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                ep.requests.append((self.path, dict(self.headers), body))
                kind, val = ep.script.pop(0) if ep.script else ("status", 500)
                if kind == "hang":
                    ep.release.wait(30)
                    return
                if kind == "status":
                    self.send_response(val)
                    self.end_headers()
                    self.wfile.write(b'{"error": {"message": "server error"}}')
                    return
                data = json.dumps(val).encode() if kind == "json" else val
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def log_message(self, *_a: Any) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/v1"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def close(self) -> None:
        self.release.set()
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def endpoint() -> Iterator[Endpoint]:
    ep = Endpoint()
    yield ep
    ep.close()


def planner(ep: Endpoint, timeout_s: float = 10.0, retries: int = 1) -> OpenAIPlanner:
    cfg = PlannerConfig(
        backend="openai",
        openai=OpenAIConfig(base_url=ep.url, model="test-vlm", timeout_s=timeout_s, retries=retries),
    )
    return OpenAIPlanner(cfg, env={"OPENAI_API_KEY": "sk-test"})


def context() -> DecisionContext:
    free = np.ones(SPEC.shape, bool)
    explored = np.zeros(SPEC.shape, bool)
    explored[90:110, 90:110] = True
    chain = [Track(1, 1.0, 0.5), Track(2, 3.0, 1.0)]
    pose = Pose2D(0.0, 0.0, 0.0)
    c = DecisionContext(pose, "arrival", chain, SPEC, free, free, explored, (-8, -8, 8, 8))
    c.image_png = png(render(SPEC, ~free, explored, None, chain, pose, None, 256))
    return c


def test_protocol_request_carries_the_map_image_and_task_and_reads_the_waypoint(endpoint: Endpoint) -> None:
    endpoint.script = [("json", completion('Going to target 2.\n```json\n{"x": 3.0, "y": 1.0, "reason": "#2"}\n```'))]
    p = planner(endpoint)
    wp = p.propose(context())
    assert wp is not None and (wp.x, wp.y, wp.source, wp.note) == (3.0, 1.0, "vlm", "#2")
    path, headers, body = endpoint.requests[0]
    assert path == "/v1/chat/completions"
    assert headers["Authorization"] == "Bearer sk-test"
    assert body["model"] == "test-vlm" and body["response_format"] == {"type": "json_object"}
    content = body["messages"][-1]["content"]
    text = next(c["text"] for c in content if c["type"] == "text")
    url = next(c["image_url"]["url"] for c in content if c["type"] == "image_url")
    assert "#1 at (1.00, 0.50)" in text and "Vehicle at x=0.00" in text
    assert url.startswith("data:image/png;base64,")
    assert base64.b64decode(url.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    assert (p.stats.calls, p.stats.requests, p.stats.invalid_answers, p.stats.fallbacks) == (1, 1, 0, 0)


def test_protocol_waypoint_as_a_list_is_read(endpoint: Endpoint) -> None:
    endpoint.script = [("json", completion('{"waypoint": [2.5, -1.5]}'))]
    wp = planner(endpoint).propose(context())
    assert wp is not None and (wp.x, wp.y) == (2.5, -1.5)


@pytest.mark.parametrize(
    "answer",
    [
        ("json", completion("I think we should go north-east.")),  # no JSON at all
        ("json", completion('{"x": 3.0, "y": ')),  # truncated JSON
        ("json", completion('{"x": "three", "y": 1}')),  # not numbers
        ("json", completion('{"x": 300.0, "y": 1.0}')),  # outside the map
        ("json", completion('{"target": 2}')),  # no coordinates
        ("json", {"choices": []}),  # not a chat completion
        ("raw", b"<html>gateway</html>"),  # not JSON at the HTTP level
    ],
    ids=["prose", "truncated", "strings", "outside", "no-xy", "no-choices", "html"],
)
def test_protocol_malformed_answers_are_counted_and_fall_back_to_offline(endpoint: Endpoint, answer: Any) -> None:
    endpoint.script = [answer, answer]
    p = planner(endpoint, retries=1)
    wp = p.propose(context())
    assert wp is not None and wp.source == "chain" and (wp.x, wp.y) == (1.0, 0.5)  # offline: next uncovered
    assert p.stats.calls == 1 and p.stats.fallbacks == 1
    assert p.stats.invalid_answers + p.stats.endpoint_failures == 1
    assert p.last_error


def test_protocol_server_errors_are_retried_then_fall_back(endpoint: Endpoint) -> None:
    endpoint.script = [("status", 503), ("json", completion('{"x": 2.0, "y": 2.0}'))]
    p = planner(endpoint, retries=1)
    wp = p.propose(context())
    assert wp is not None and (wp.x, wp.y, wp.source) == (2.0, 2.0, "vlm")
    assert p.stats.requests == 2 and p.stats.fallbacks == 0
    endpoint.script = [("status", 500), ("status", 500)]
    wp = p.propose(context())
    assert wp is not None and wp.source == "chain"
    assert p.stats.endpoint_failures == 1 and p.stats.calls == 2 and p.stats.requests == 4


def test_protocol_timeouts_are_retried_then_fall_back(endpoint: Endpoint) -> None:
    endpoint.script = [("hang", None), ("hang", None)]
    p = planner(endpoint, timeout_s=0.5, retries=1)
    wp = p.propose(context())
    assert wp is not None and wp.source == "chain"
    assert p.stats.requests == 2 and p.stats.endpoint_failures == 1 and p.stats.fallbacks == 1
    assert "timed out" in p.last_error.lower()


def test_protocol_unreachable_endpoint_falls_back() -> None:
    cfg = PlannerConfig(backend="openai", openai=OpenAIConfig(base_url="http://127.0.0.1:9/v1", retries=0))
    p = OpenAIPlanner(cfg, env={})
    wp = p.propose(context())
    assert wp is not None and wp.source == "chain" and p.stats.endpoint_failures == 1
