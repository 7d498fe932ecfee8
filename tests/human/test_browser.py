"""End to end in a real browser: a waiting "training run", the labelling page in Chromium, the labels back.

Drives Debian's ``/usr/bin/chromium`` through Playwright (Playwright's own browser download is not used).
Skipped when either is missing, unless ``PBRL_REQUIRE_BROWSER=1`` (CI), where that is a failure.
"""

from __future__ import annotations

import json
import math
import os
import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from test_server import add_session

from pbrl_envs.human.browser import CHROMIUM, launch_chromium
from pbrl_envs.human.server import LabelServer, make_server
from pbrl_envs.human.store import LABEL_VALUES, LabelStore

pytestmark = pytest.mark.browser

RUN = "backflip-rime-seed0"
SEGMENT = 10
"""Short segments: ten pairs render in about a second."""
TIMEOUT_S = 60.0

# The ten answers, in the order the pairs are shown: five clicks, then five key presses.
CLICKS = ["left", "right", "equal", "skip", "left"]
KEYS = [("ArrowRight", "right"), ("a", "left"), ("3", "equal"), ("Space", "skip"), ("ArrowUp", "equal")]


def _unavailable() -> str | None:
    """Why the browser test cannot run here, or ``None``."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the playwright module is not installed (pip install playwright==1.65.2)"
    if not CHROMIUM.exists():
        return f"no Chromium at {CHROMIUM} (apt-get install chromium)"
    return None


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    reason = _unavailable()
    if reason is not None:
        if os.environ.get("PBRL_REQUIRE_BROWSER") == "1":
            pytest.fail(f"PBRL_REQUIRE_BROWSER=1 but {reason}")
        pytest.skip(reason)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        chromium = launch_chromium(playwright)
        try:
            yield chromium
        finally:
            chromium.close()


@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[LabelStore, LabelServer]]:
    store = LabelStore(tmp_path / "labels")
    server = make_server(store, port=0)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)
    thread.start()
    try:
        yield store, server
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=10)


def training_run_waits_for_labels(store: LabelStore, pairs: int, timeout_s: float) -> dict[str, Any]:
    """A real run's ``query()`` with the human teacher: it renders, queues and blocks until answered.

    Returns:
        ``labels``: what ``query()`` returned, in the order asked; ``starts``: the (start0, start1) pairs.
    """
    human = {"label_dir": str(store.directory), "run_name": RUN, "algorithm": "rime", "timeout_s": timeout_s}
    human.update(announce=False, poll_s=0.05, clips={"width": 64, "height": 48})
    env = gym.make("PbRL/Hopper-backflip-human-v0", segment_length=SEGMENT, human=human).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(2 * pairs * SEGMENT):
        env.step(rng.uniform(-1, 1, 3).astype(np.float32))
    starts0 = np.arange(pairs) * SEGMENT
    starts1 = starts0 + pairs * SEGMENT
    try:
        feedback = env.query(starts0, starts1)
    finally:
        env.close()
    assert env.feedback_used == pairs
    return {"labels": feedback.labels, "starts": list(zip(starts0.tolist(), starts1.tolist(), strict=True))}


CLIPS_SHOWN = """([previous, kind]) => {
    const box = document.getElementById("pair");
    if (!box.dataset.pair || box.dataset.pair === previous || box.hidden) return false;
    if (document.getElementById("btn-left").disabled) return false;
    return ["left", "right"].every((side) => {
        const video = document.getElementById(`clip-${side}`);
        const image = document.getElementById(`clip-${side}-image`);
        // Each side shows exactly one element, decoded: a video playing its first frames, or an image.
        if (kind === "video") {
            return !video.hidden && image.hidden && video.readyState >= 2 && video.videoWidth > 0
                && !video.paused && !video.ended;
        }
        return video.hidden && !image.hidden && image.complete && image.naturalWidth > 0;
    });
}"""
"""True once a new pair is shown, both of its clips decoded as ``kind`` ("video" or "image"), buttons live."""


def shown_pair(page: Any, previous: str | None, kind: str = "video") -> str:
    """Wait until a new pair is shown with both clips loaded and the buttons live; return its id."""
    page.wait_for_function(CLIPS_SHOWN, arg=[previous, kind])
    return page.get_attribute("#pair", "data-pair")


LOOPED = """(id) => {
    const video = document.getElementById(id);
    const seen = (window.seen ??= {});
    const state = (seen[id] ??= { latest: 0, looped: false });
    if (video.currentTime < state.latest - 0.1) state.looped = true;  // back at the start: it looped
    state.latest = video.currentTime;
    return state.looped && !video.paused && !video.ended;
}"""
"""Polled on every animation frame: true once the video has wrapped around and is still playing."""

FRAME_PIXELS = """(id) => {
    const video = document.getElementById(id);
    const canvas = document.createElement("canvas");
    canvas.width = video.videoWidth;
    canvas.height = video.videoHeight;
    const context = canvas.getContext("2d");
    context.drawImage(video, 0, 0);
    const pixels = context.getImageData(0, 0, canvas.width, canvas.height).data;
    return pixels.some((value, index) => index % 4 !== 3 && value > 0) ? Array.from(pixels) : null;
}"""
"""The RGBA pixels of the frame the video shows, once it shows one (``null`` before)."""


def assert_the_clips_play_their_files(page: Any, store: LabelStore, pair_id: str, frames: int) -> None:
    """Both sides play their clip file in a loop, at its size and length, and show its decoded frames."""
    import imageio_ffmpeg

    for side, name in enumerate(("left", "right")):
        path = store.clip_for(pair_id, side, "alice")
        assert path.suffix == ".webm"
        reader = imageio_ffmpeg.read_frames(str(path))
        meta = next(reader)
        width, height = meta["size"]
        decoded = np.array([np.frombuffer(f, np.uint8).reshape(height, width, 3) for f in reader])
        assert (width, height) == (64, 48) and len(decoded) == frames
        video = f"document.getElementById('clip-{name}')"
        shown = page.evaluate(f"() => [{video}.videoWidth, {video}.videoHeight, {video}.duration]")
        assert shown[:2] == [64, 48] and shown[2] == pytest.approx(frames / 25.0, abs=0.02)
        page.wait_for_function(LOOPED, arg=f"clip-{name}", polling="raf")
        pixels = page.wait_for_function(FRAME_PIXELS, arg=f"clip-{name}").json_value()
        frame = np.array(pixels, dtype=np.uint8).reshape(height, width, 4)[..., :3].astype(float)
        # The browser's frame is one of the file's (any, as it plays): within a few levels of the closest.
        mse = ((decoded.astype(float) - frame) ** 2).mean(axis=(1, 2, 3))
        assert 10 * np.log10(255.0**2 / mse.min()) > 30, (name, mse.min())


def test_labels_given_in_the_browser_reach_the_waiting_run(browser, served):
    store, server = served
    token = store.add_labeller("alice")
    page = browser.new_page()
    page.set_default_timeout(TIMEOUT_S * 1000)
    problems: list[str] = []
    page.on("console", lambda message: message.type in ("error", "warning") and problems.append(message.text))
    page.on("pageerror", lambda error: problems.append(str(error)))

    page.goto(f"{server.url}/?token={token}")
    page.wait_for_function("() => document.getElementById('status').textContent === 'Nothing to label yet'")
    assert page.is_disabled("#btn-left") and page.is_hidden("#pair")

    with ThreadPoolExecutor(max_workers=1) as pool:
        run = pool.submit(training_run_waits_for_labels, store, 10, TIMEOUT_S)
        given: dict[str, str] = {}
        pair_id = shown_pair(page, None)  # found by polling, without a reload
        assert_the_clips_play_their_files(page, store, pair_id, SEGMENT)
        assert page.text_content("#waiting") == "waiting: run 1 (session 1, 10 pairs)"
        assert page.text_content("#pending") == "10 pairs waiting"
        for step, answer in enumerate(CLICKS):
            given[pair_id] = answer
            page.click(f"#btn-{answer}")
            pair_id = shown_pair(page, pair_id)
            assert page.text_content("#answered") == f"{step + 1} answered by you"
        for step, (key, answer) in enumerate(KEYS):
            given[pair_id] = answer
            page.keyboard.press(key)
            if step < len(KEYS) - 1:
                pair_id = shown_pair(page, pair_id)
        got = run.result(timeout=TIMEOUT_S)

    page.wait_for_function("() => document.getElementById('status').textContent === 'Nothing to label yet'")
    assert page.text_content("#answered") == "10 answered by you"
    assert page.text_content("#waiting") == "no run is waiting"
    assert RUN not in page.content() and "rime" not in page.content()
    page.close()

    # query() returned, for each pair it asked, exactly the answer given to that pair in the browser.
    assert len(given) == 10
    stored = {pair_id: row for pair_id, row in zip(given, store.labels(list(given)), strict=True)}
    assert {row.labeller for row in stored.values()} == {"alice"}
    # Sides are randomised per pair: "left" on a swapped pair means the run's second segment.
    answer_of = {(row.start0, row.start1): (given[pair_id], row.swapped) for pair_id, row in stored.items()}
    assert set(answer_of) == set(got["starts"])
    assert 0 < sum(swapped for _, swapped in answer_of.values()) < 10
    for pair, label in zip(got["starts"], got["labels"].tolist(), strict=True):
        answer, swapped = answer_of[pair]
        expected = LABEL_VALUES[answer]
        if swapped and expected in (0.0, 1.0):
            expected = 1.0 - expected
        assert math.isnan(label) if expected is None else label == expected, (pair, answer, swapped, label)
    assert problems == []


def alice_and_bob_on_one_run(store: LabelStore, pairs: int, suffix: str) -> tuple[str, list[str]]:
    """Two labellers, a run with ``pairs`` pairs of ``suffix`` clips; alice's token and the pair ids."""
    token = store.add_labeller("alice")
    store.add_labeller("bob")
    store.open_run(RUN, "PbRL/Walker-walk-human-v0")
    return token, add_session(store, RUN, 1, pairs, suffix=suffix)


def test_a_fast_double_press_answers_only_the_pair_shown_and_a_conflict_moves_on(browser, served):
    store, server = served
    token, pair_ids = alice_and_bob_on_one_run(store, 3, ".webm")
    page = browser.new_page()
    page.set_default_timeout(TIMEOUT_S * 1000)
    posts: list[str] = []
    page.on("request", lambda request: request.method == "POST" and posts.append(request.post_data))
    page.goto(f"{server.url}/?token={token}")

    first = shown_pair(page, None)
    # Three presses in one task: only the first may count, the buttons are off until the next pair loads.
    page.evaluate(
        """() => { for (const key of ["a", "a", "d"]) {
            document.dispatchEvent(new KeyboardEvent("keydown", { key, bubbles: true }));
        } }"""
    )
    second = shown_pair(page, first)
    assert len(posts) == 1 and json.loads(posts[0]) == {"pair": first, "label": "left"}
    labels = dict(zip(pair_ids, store.labels(pair_ids), strict=True))
    assert [pair_id for pair_id in pair_ids if labels[pair_id].labelled] == [first]
    assert labels[first].label == 0.0

    # Bob answers the pair alice is looking at: her answer is refused (409) and the page moves on.
    assert store.record_label(second, "right", "bob")
    page.click("#btn-left")
    third = shown_pair(page, second)
    assert "answered that pair first" in page.text_content("#status")
    assert {first, second, third} == set(pair_ids)
    assert store.labels([second])[0].labeller == "bob" and store.labels([second])[0].label == 1.0
    assert not store.labels([third])[0].labelled
    page.close()


def test_a_pair_another_labeller_holds_is_not_shown_and_the_page_says_why(browser, served):
    """Here with the animated WebP clips of a labelling directory made before WebM: shown as images."""
    store, server = served
    token, pair_ids = alice_and_bob_on_one_run(store, 2, ".webp")
    held_by_bob = store.next_pair("bob").pair_id  # bob's page shows it (his lease: 300 s)
    page = browser.new_page()
    page.set_default_timeout(TIMEOUT_S * 1000)
    page.goto(f"{server.url}/?token={token}")

    shown = shown_pair(page, None, kind="image")
    assert shown != held_by_bob and shown in pair_ids
    sizes = "() => ['left', 'right'].map((s) => document.getElementById(`clip-${s}-image`).naturalWidth)"
    assert page.evaluate(sizes) == [8, 8]
    page.click("#btn-right")
    page.wait_for_function(
        "() => document.getElementById('status').textContent === "
        "'The waiting pairs are being labelled by others'"
    )
    assert page.text_content("#pending") == "1 pair waiting" and page.is_hidden("#pair")
    assert store.record_label(held_by_bob, "left", "bob")
    page.wait_for_function("() => document.getElementById('status').textContent === 'Nothing to label yet'")
    assert [row.labeller for row in store.labels([shown, held_by_bob])] == ["alice", "bob"]
    page.close()


def page_with_label_route(browser: Any, server: LabelServer, token: str, route: Any) -> Any:
    """Alice's labelling page, with every ``POST /api/label`` of it going through ``route`` first."""
    page = browser.new_page()
    page.set_default_timeout(TIMEOUT_S * 1000)
    page.route("**/api/label", route)
    page.goto(f"{server.url}/?token={token}")
    return page


def test_an_answer_whose_request_failed_is_sent_again_until_it_is_stored(browser, served):
    store, server = served
    token, pair_ids = alice_and_bob_on_one_run(store, 2, ".webm")
    posts: list[str] = []

    def flaky_network(route: Any) -> None:
        posts.append(route.request.post_data)
        if len(posts) == 1:
            route.abort("connectionreset")  # never reached the server
        elif len(posts) == 2:
            route.fulfill(status=503, body="busy")  # the server was overloaded
        else:
            route.continue_()

    page = page_with_label_route(browser, server, token, flaky_network)
    first = shown_pair(page, None)
    page.click("#btn-left")
    page.wait_for_function("() => document.getElementById('status').textContent.includes('sending it again')")
    second = shown_pair(page, first)
    assert [json.loads(body) for body in posts] == [{"pair": first, "label": "left"}] * 3
    assert page.text_content("#status") == "Your answer was saved."
    assert page.text_content("#answered") == "1 answered by you"
    row = store.labels([first])[0]
    assert (row.labelled, row.label, row.labeller) == (True, 0.0, "alice")
    assert second in pair_ids and not store.labels([second])[0].labelled
    page.close()


def test_an_answer_whose_reply_was_lost_is_sent_again_and_not_counted_twice(browser, served):
    store, server = served
    token, pair_ids = alice_and_bob_on_one_run(store, 2, ".webm")
    posts: list[str] = []

    def lost_reply(route: Any) -> None:
        posts.append(route.request.post_data)
        if len(posts) == 1:
            route.fetch()  # the server stores it ...
            route.abort("connectionreset")  # ... but the reply never reaches the page
        else:
            route.continue_()

    page = page_with_label_route(browser, server, token, lost_reply)
    first = shown_pair(page, None)
    page.click("#btn-right")
    shown_pair(page, first)
    assert len(posts) == 2 and json.loads(posts[1]) == {"pair": first, "label": "right"}
    assert page.text_content("#status") == "Your answer to that pair was saved already; here is the next one."
    assert store.answered_by("alice") == 1 and store.labels([first])[0].label == 1.0
    page.close()
