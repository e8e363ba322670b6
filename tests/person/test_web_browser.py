"""``april web`` in a real browser: headless Chromium driven by Selenium.

The page is served by uvicorn in a thread (the app of ``april web --env
mountain_car --budget 22 --iterations 4``). A person's session: the page
loads with the token, its canvases are drawn (a screenshot's pixels), three
answers by clicking and one by keyboard with a reload in between; then the log
equals the log that the same answers give through the terminal's Session.

Needs Debian's ``chromium`` and ``chromium-driver`` (``.ci/run`` installs
them); without them the test is skipped, saying so. ``APRIL_WEB_SCREENSHOT=PATH``
also saves a screenshot of the page mid-session there (docs/web.png).
"""

import io
import os
import shutil
import threading
import time

import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")
webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed "
                                "(pip install 'april-jax[test]')")

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
if not (CHROMIUM and DRIVER):
    pytest.skip("headless Chromium is not installed: apt-get install chromium chromium-driver "
                "(.ci/run does it)", allow_module_level=True)

from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.common.keys import Keys  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402
from test_web import ITERATIONS, mountain_car_session, records, stripped  # noqa: E402

from april_jax import person as ia  # noqa: E402
from april_jax.person import web  # noqa: E402

TIMEOUT = 300


@pytest.fixture()
def server(tmp_path):
    import socket

    import uvicorn

    log = tmp_path / "log.jsonl"
    page = web.WebSession(mountain_car_session(log), ITERATIONS)
    token = "browser-token-42"
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(16)
    server = uvicorn.Server(uvicorn.Config(web.make_app(page, token), log_level="warning",
                                           lifespan="off"))
    page.start()
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{sock.getsockname()[1]}", token, log
    server.should_exit = True
    thread.join(10)
    sock.close()


@pytest.fixture()
def browser():
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1200,1150"):
        opts.add_argument(arg)
    driver = webdriver.Chrome(service=webdriver.ChromeService(DRIVER), options=opts)
    yield driver
    driver.quit()


def _wait_query(driver, iteration):
    """Wait until query ``iteration`` is open and its answer buttons are enabled."""
    def ready(d):
        title = d.find_element(By.ID, "new-title").text
        return (f"query {iteration} of" in title
                and d.find_element(By.ID, "ans-y").is_enabled())
    WebDriverWait(driver, TIMEOUT, poll_frequency=0.1).until(ready)


def _not_blank(png: bytes) -> float:
    """Fraction of a screenshot's pixels that differ from its most common colour."""
    import numpy as np
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).reshape(-1, 3)
    colours, counts = np.unique(img, axis=0, return_counts=True)
    return 1.0 - counts.max() / counts.sum()


def test_a_person_answers_in_the_browser(server, browser, tmp_path):
    base, token, log = server
    browser.get(f"{base}/?token=wrong")
    assert "403" in browser.find_element(By.TAG_NAME, "body").text
    t0 = time.perf_counter()
    browser.get(f"{base}/?token={token}")
    _wait_query(browser, 1)
    first_query = time.perf_counter() - t0
    # The animations are drawn: the canvases are not blank, and they move.
    for side in ("side-best", "side-new"):
        for kind in ("scene", "plots"):
            canvas = browser.find_element(By.CSS_SELECTOR, f"#{side} canvas.{kind}")
            assert _not_blank(canvas.screenshot_as_png) > 0.02, (side, kind)
    # The hidden criterion stays hidden until asked for.
    numbers = browser.find_element(By.CSS_SELECTOR, "#side-new .numbers")
    assert not numbers.is_displayed()
    browser.find_element(By.ID, "numbers").click()
    assert numbers.is_displayed() and "steps" in numbers.text
    browser.find_element(By.ID, "numbers").click()
    assert not numbers.is_displayed()
    scene = browser.find_element(By.CSS_SELECTOR, "#side-best canvas.scene")
    # Rewind with the scrubber (which pauses), then play: the car moves.
    browser.execute_script("const s = document.getElementById('scrub'); s.value = 0; "
                           "s.dispatchEvent(new Event('input'));")
    play = browser.find_element(By.ID, "play")
    assert play.text == "play"
    play.click()
    before = scene.screenshot_as_png
    time.sleep(1.0)
    assert scene.screenshot_as_png != before  # the car moves

    # Three answers by clicking, a reload in between, one by keyboard.
    browser.find_element(By.ID, "ans-y").click()
    _wait_query(browser, 2)
    browser.find_element(By.ID, "ans-n").click()
    _wait_query(browser, 3)
    shot = os.environ.get("APRIL_WEB_SCREENSHOT")
    if shot:
        browser.find_element(By.ID, "scrub").send_keys(Keys.END)  # a telling frame
        time.sleep(0.3)
        browser.save_screenshot(shot)
    browser.refresh()
    _wait_query(browser, 3)
    assert len(browser.find_elements(By.CSS_SELECTOR, "#history .thumb")) == 2
    browser.find_element(By.ID, "ans-e").click()
    _wait_query(browser, 4)
    browser.find_element(By.TAG_NAME, "body").send_keys(Keys.ARROW_RIGHT)  # right: new is better
    WebDriverWait(browser, TIMEOUT).until(
        lambda d: "Session complete" in d.find_element(By.ID, "message").text)
    assert "learned utility" in browser.find_element(By.ID, "summary").text
    assert len(browser.find_elements(By.CSS_SELECTOR, "#history .thumb")) == 4
    elapsed = time.perf_counter() - t0

    answers = [r["answer"] for r in records(log)[1:]]
    assert answers == ["y", "n", "e", "y"]
    terminal = mountain_car_session(tmp_path / "terminal.jsonl")
    person = ia.TerminalExpert(stdin=io.StringIO("y\nn\ne\ny\n"), stdout=io.StringIO(),
                               png=None)
    assert terminal.run(person, ITERATIONS) == "done"
    assert stripped(tmp_path / "terminal.jsonl") == stripped(log)
    print(f"\nbrowser session: first query {first_query:.1f} s, all {elapsed:.1f} s")
