"""The window in a real browser: headless Chromium driven by selenium against a real server.

Needs Debian's `chromium` and `chromium-driver` (CI installs them); skips without them.
FORESTCL_SCREENSHOT=docs/gui.png saves the README's screenshot, at a larger picture size.
"""

import os
import shutil
import socket
import threading
import time

import pytest

pytest.importorskip("starlette", reason="the gui extra (starlette, uvicorn) is not installed")
webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (the test extra)")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
if not (CHROMIUM and CHROMEDRIVER):
    pytest.skip("Chromium and its driver are not installed (apt-get install chromium chromium-driver)",
                allow_module_level=True)

import uvicorn
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By
from selenium.webdriver.support.ui import WebDriverWait

from forestcl.app.gui import create_app

SCREENSHOT = os.environ.get("FORESTCL_SCREENSHOT")
WIDTH, HEIGHT = (960, 540) if SCREENSHOT else (160, 90)


@pytest.fixture(scope="module")
def url():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(create_app(port), host="127.0.0.1", port=port,
                                           log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    for _ in range(200):
        if server.started:
            break
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}/"
    server.should_exit = True
    thread.join(timeout=10)


@pytest.fixture(scope="module")
def browser():
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1400,860"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=webdriver.ChromeService(executable_path=CHROMEDRIVER), options=options)
    yield driver
    driver.quit()


def state(driver):
    return driver.execute_script("return document.body.dataset.state")


def wait_for(driver, wanted, timeout=120):
    WebDriverWait(driver, timeout).until(lambda d: state(d) in wanted)
    return state(driver)


def click_then_wait(driver, element, wanted=("done",)):
    """Click, see the page start working, and wait for it to end in one of `wanted`."""
    src = driver.find_element(By.ID, "picture").get_attribute("src")
    driver.execute_script("document.body.dataset.state = 'clicked'")
    element.click()
    return wait_for(driver, wanted), src


def type_into(driver, name, text):
    box = driver.find_element(By.ID, name)
    box.clear()
    box.send_keys(text)


def picture_stats(driver):
    """The picture's natural size, the spread of its green values (0 for a blank) and a checksum;
    None while a new picture is loading."""
    return driver.execute_script("""
        const img = document.getElementById('picture');
        if (!img.complete || img.naturalWidth === 0) return null;     // a new picture on its way
        const c = document.createElement('canvas');
        c.width = img.naturalWidth; c.height = img.naturalHeight;
        const g = c.getContext('2d'); g.drawImage(img, 0, 0);
        const d = g.getImageData(0, 0, c.width, c.height).data;
        let sum = 0, sq = 0, n = 0, check = 0;
        for (let i = 0; i < d.length; i += 4) {
          const v = d[i + 1]; sum += v; sq += v * v; n++;
          check = (check * 31 + d[i] + 7 * v + 13 * d[i + 2]) % 1000000007;
        }
        const mean = sum / n;
        return [img.naturalWidth, img.naturalHeight, Math.sqrt(sq / n - mean * mean), check];""")


def test_generate_orbit_grow_and_a_bad_value(url, browser):
    browser.get(url)
    WebDriverWait(browser, 30).until(lambda d: d.find_elements(By.ID, "trees"))
    assert state(browser) == "idle"
    assert browser.find_element(By.ID, "trees").get_attribute("name") == "trees"
    assert browser.find_element(By.ID, "ratio-slider")          # a slider beside the number box
    type_into(browser, "trees", "3")
    browser.find_element(By.CSS_SELECTOR, "#section-image summary").click()     # open a section
    type_into(browser, "width", str(WIDTH))
    type_into(browser, "height", str(HEIGHT))

    browser.execute_script("""
        window.kinds = [];
        new MutationObserver(() => kinds.push(document.getElementById('picture').dataset.kind))
            .observe(document.getElementById('picture'), {attributes: true, attributeFilter: ['src']});""")
    ended, _ = click_then_wait(browser, browser.find_element(By.ID, "generate"))
    assert ended == "done"
    assert browser.execute_script("return kinds") == ["draft", "final"]    # the draft came first
    assert browser.find_element(By.ID, "message").text.startswith(f"final {WIDTH}×{HEIGHT} in ")
    width, height, spread, generated = picture_stats(browser)
    assert (width, height) == (WIDTH, HEIGHT) and spread > 5
    assert browser.find_element(By.ID, "progress").get_attribute("value") == "1"

    # Drag to orbit: the camera moves round the look-at point and the picture is drawn again.
    picture = browser.find_element(By.ID, "picture")
    assert browser.find_element(By.ID, "camera").get_attribute("value") == ""     # framed by itself
    browser.execute_script("document.body.dataset.state = 'clicked'")
    ActionChains(browser).click_and_hold(picture).move_by_offset(60, 10).move_by_offset(60, 0) \
        .release().perform()
    wait_for(browser, ("done",))
    camera = browser.find_element(By.ID, "camera").get_attribute("value")
    assert camera.count(",") == 2 and picture.get_attribute("data-kind") == "final"
    width, height, _, orbited = picture_stats(browser)
    assert (width, height) == (WIDTH, HEIGHT) and orbited != generated

    ended, src = click_then_wait(browser, browser.find_element(By.ID, "grow"))
    width, height, _, grown = picture_stats(browser)
    assert ended == "done" and (width, height) == (WIDTH, HEIGHT) and grown != orbited
    assert browser.find_element(By.ID, "camera").get_attribute("value") == camera   # the same view

    if SCREENSHOT:
        browser.execute_script("document.getElementById('settings').scrollTop = 0")
        browser.save_screenshot(SCREENSHOT)

    type_into(browser, "ratio", "1.5")
    ended, src = click_then_wait(browser, browser.find_element(By.ID, "generate"), ("error",))
    assert ended == "error"
    message = browser.find_element(By.ID, "error-ratio").text
    assert "--ratio" in message and "(0, 1)" in message and "1.5" in message
    assert "bad" in browser.find_element(By.ID, "row-ratio").get_attribute("class")
    assert picture.get_attribute("src") == src                  # nothing else changed

    # Fixed, it draws again: the server went on.
    type_into(browser, "ratio", "0.7")
    assert click_then_wait(browser, browser.find_element(By.ID, "generate"))[0] == "done"
    assert browser.find_element(By.ID, "error-ratio").text == ""


def small_forest_page(url, browser):
    """The page afresh, set for three trees at the tests' picture size."""
    browser.get(url)
    WebDriverWait(browser, 30).until(lambda d: d.find_elements(By.ID, "trees"))
    type_into(browser, "trees", "3")
    browser.find_element(By.CSS_SELECTOR, "#section-image summary").click()
    type_into(browser, "width", str(WIDTH))
    type_into(browser, "height", str(HEIGHT))


def test_random_seed_and_live_draft(url, browser):
    small_forest_page(url, browser)
    browser.find_element(By.ID, "live").click()
    seed = browser.find_element(By.ID, "seed").get_attribute("value")
    browser.find_element(By.ID, "random-seed").click()
    assert browser.find_element(By.ID, "seed").get_attribute("value") != seed
    WebDriverWait(browser, 60).until(
        lambda d: (d.find_element(By.ID, "picture").get_attribute("data-kind") == "draft"
                   and state(d) == "done"))
    width, height, spread, _ = picture_stats(browser)
    assert width < WIDTH and spread > 5                      # the preview's draft


def test_play_draws_the_wind_moment_after_moment(url, browser):
    small_forest_page(url, browser)
    browser.find_element(By.CSS_SELECTOR, "#section-wind summary").click()
    play = browser.find_element(By.ID, "play")
    play.click()                                   # no wind yet: it says so and stays still
    assert "speed" in browser.find_element(By.ID, "error-wind").text and play.text == "play"
    type_into(browser, "wind", "20")
    play.click()
    assert play.text == "pause"
    # Each draft comes as the last one is done, so the page is seldom idle: follow the pictures.
    times, sums = set(), set()
    deadline = time.monotonic() + 120
    while len(sums) < 3 and time.monotonic() < deadline:
        stats = picture_stats(browser)
        if stats is not None:
            sums.add(stats[3])
        times.add(browser.find_element(By.ID, "time").get_attribute("value"))
        time.sleep(0.05)
    play.click()
    assert play.text == "play"
    assert len(sums) >= 3 and len(times) >= 3       # the trees moved, the clock ran
    assert wait_for(browser, ("done",)) == "done"   # and it stops after the draft in hand
    assert browser.find_element(By.ID, "picture").get_attribute("data-kind") == "draft"
