"""Drives the operator page in Debian's headless chromium for tests/operator.rs.

Usage: operator_page.py URL PROFILE_DIR. Reads one command per line on stdin and answers
each with one JSON line on stdout:

  state                     what the page shows (after its first poll)
  wait-state STATE SECONDS  waits until the page shows the gate in STATE, then `state`
  press BUTTON              clicks HOLD or DISARM (`hold`, `disarm`), waits for the reply
  polls                     how many times the page has polled so far
  screenshot PATH           saves a PNG of the whole page
  quit

The browser runs with the network closed (no first-run, sync, component updates or
background requests) and a fresh profile.
"""

import base64
import json
import sys
import time

from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By
from selenium.webdriver.support.ui import WebDriverWait


def browser(profile):
    options = webdriver.ChromeOptions()
    options.binary_location = "/usr/bin/chromium"
    for flag in [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-dev-shm-usage",
        "--window-size=1400,1700",
        f"--user-data-dir={profile}",
    ]:
        options.add_argument(flag)
    return webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=options)


def polls(driver):
    return int(driver.find_element(By.ID, "link").get_attribute("data-polls") or "0")


# Read in one script: the page redraws every 250 ms, so elements found one call earlier
# may be gone by the next.
READ_PAGE = """
const t = (id) => document.getElementById(id).textContent.trim();
return {
  gate_state: t("gate-state").toLowerCase(),
  registration: t("registration"),
  armed_with: t("armed-with"),
  reasons: [...document.querySelectorAll("#reasons li code")].map((c) => c.textContent.trim()),
  stages: [...document.querySelectorAll("#stages tbody tr")].map((r) => {
    const c = [...r.cells].map((d) => d.textContent.trim());
    return { stage: c[0], alive: c[2], health: c[3], state: c[8] };
  }),
  link: t("link"),
  polls: Number(document.getElementById("link").dataset.polls || "0"),
};
"""


def state(driver):
    WebDriverWait(driver, 20).until(lambda d: polls(d) >= 1)
    return driver.execute_script(READ_PAGE)


def main():
    url, profile = sys.argv[1], sys.argv[2]
    driver = browser(profile)
    try:
        driver.get(url)
        for line in sys.stdin:
            words = line.split()
            if not words:
                continue
            cmd = words[0]
            if cmd == "state":
                out = state(driver)
            elif cmd == "wait-state":
                want, seconds = words[1], float(words[2])
                deadline = time.monotonic() + seconds
                out = state(driver)
                while out["gate_state"] != want and time.monotonic() < deadline:
                    time.sleep(0.1)
                    out = state(driver)
            elif cmd == "press":
                button = words[1]
                driver.execute_script("document.getElementById('reply').dataset.op = ''")
                driver.find_element(By.ID, button).click()
                WebDriverWait(driver, 15).until(
                    lambda d: d.find_element(By.ID, "reply").get_attribute("data-op") == button)
                reply = driver.find_element(By.ID, "reply")
                out = {"accepted": reply.get_attribute("data-accepted") == "true",
                       "text": reply.text}
            elif cmd == "polls":
                out = {"polls": polls(driver)}
            elif cmd == "screenshot":
                # The whole page, not only the window: clip to the content's size.
                size = driver.execute_cdp_cmd("Page.getLayoutMetrics", {})["cssContentSize"]
                shot = driver.execute_cdp_cmd("Page.captureScreenshot", {
                    "format": "png",
                    "captureBeyondViewport": True,
                    "clip": {"x": 0, "y": 0, "width": size["width"],
                             "height": size["height"], "scale": 1},
                })
                with open(words[1], "wb") as f:
                    f.write(base64.b64decode(shot["data"]))
                out = {"saved": True}
            elif cmd == "quit":
                print(json.dumps({"bye": True}), flush=True)
                break
            else:
                out = {"error": f"unknown command {cmd!r}"}
            print(json.dumps(out), flush=True)
    finally:
        driver.quit()


if __name__ == "__main__":
    main()
