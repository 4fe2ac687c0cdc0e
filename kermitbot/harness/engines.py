"""The three browser engines Debian ships, behind one small page interface, so that a
participant's journey is written once and run in each: Chromium (Playwright), Firefox
(puppeteer-core over WebDriver BiDi, through ``firefox_bridge.mjs``) and WebKitGTK, Safari's
engine (Selenium and Debian's ``WebKitWebDriver``, on a virtual X display). None of them
downloads a browser.

A page here does only what a participant does (opens a link, clicks, checks a box, presses a
key) and what a test reads (a script evaluated in the page); everything else (texts,
visibility, waiting for a condition) is built on those, once, in :class:`EnginePage`.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

ENGINES = ("chromium", "firefox", "webkit")
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
FIREFOX = "/usr/bin/firefox-esr"
WEBKIT_DRIVER = "/usr/bin/WebKitWebDriver"
WEBKIT_BROWSER = "/usr/lib/x86_64-linux-gnu/webkit2gtk-4.1/MiniBrowser"
BRIDGE = Path(__file__).with_name("firefox_bridge.mjs")
WIDTH, HEIGHT = 1366, 768

# the uncaught errors of the current document, for an engine whose driver reports none
_COLLECT_ERRORS = """() => {
  if (!window.__harnessErrors) {
    window.__harnessErrors = [];
    addEventListener("error", (e) => window.__harnessErrors.push(String(e.message)));
    addEventListener("unhandledrejection", (e) => window.__harnessErrors.push(String(e.reason)));
  }
}"""


class EnginePage:
    """One browser window showing one page, in one engine."""

    engine: str
    version: str

    # --- what differs by engine -----------------------------------------------------------
    def goto(self, url: str) -> None:
        raise NotImplementedError

    @property
    def url(self) -> str:
        raise NotImplementedError

    def click(self, selector: str) -> None:
        raise NotImplementedError

    def press(self, key: str) -> None:
        """A key pressed and released: a character (``"/"``, ``"z"``) or a key name
        (``"ArrowLeft"``, ``"Enter"``) as ``KeyboardEvent.key`` names it."""
        raise NotImplementedError

    def evaluate(self, source: str, arg: Any = None) -> Any:
        """The result of the JavaScript function ``source`` called with ``arg`` in the page
        (awaited if it returns a promise)."""
        raise NotImplementedError

    def errors(self) -> list[str]:
        """The page's uncaught script errors since the last call."""
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    # --- built on those, once -------------------------------------------------------------
    def wait(self, ms: float) -> None:
        time.sleep(ms / 1000)

    def wait_until(self, condition: Callable[[], bool], what: str, seconds: float = 20) -> None:
        """Let the page run until ``condition()`` holds; fails saying ``what`` after ``seconds``."""
        deadline = time.monotonic() + seconds
        while not condition():
            assert time.monotonic() < deadline, f"{self.engine}: {what}"
            self.wait(25)

    def text(self, selector: str) -> str | None:
        text = self.evaluate("(s) => document.querySelector(s)?.textContent ?? null", selector)
        return None if text is None else str(text)

    def attribute(self, selector: str, name: str) -> str | None:
        value = self.evaluate(
            "([s, name]) => document.querySelector(s)?.getAttribute(name) ?? null",
            [selector, name],
        )
        return None if value is None else str(value)

    def visible(self, selector: str) -> bool:
        return bool(
            self.evaluate(
                """(s) => { const el = document.querySelector(s);
                  if (!el) return false;
                  const box = el.getBoundingClientRect();
                  const shown = getComputedStyle(el).visibility !== "hidden";
                  return shown && box.width > 0 && box.height > 0; }""",
                selector,
            )
        )

    def shows(self, selector: str) -> bool:
        """Whether the page shows ``selector`` now; False while it is between two documents
        (a script evaluated during a navigation fails in every engine)."""
        try:
            return self.visible(selector)
        except Exception:
            return False

    def wait_for_text(self, selector: str, text: str, seconds: float = 20) -> None:
        self.wait_until(
            lambda: (self.text(selector) or "").strip() == text,
            f"{selector} never read {text!r} (it read {self.text(selector)!r})",
            seconds,
        )

    def wait_for_visible(self, selector: str, seconds: float = 20) -> None:
        self.wait_until(lambda: self.visible(selector), f"{selector} never shown", seconds)

    def check(self, selector: str) -> None:
        if not self.evaluate("(s) => document.querySelector(s).checked", selector):
            self.click(selector)

    def fill(self, selector: str, text: str) -> None:
        """Types into a text field as a participant would, one key at a time."""
        self.click(selector)
        for character in text:
            self.press(character)


class PlaywrightPage(EnginePage):
    """A page of Playwright's (Chromium), as an :class:`EnginePage`."""

    engine = "chromium"

    def __init__(self, page: Any) -> None:
        self.page = page
        self.version = str(page.context.browser.version) if page.context.browser else "?"
        self._errors: list[str] = []
        page.on("pageerror", lambda e: self._errors.append(str(e)))

    def goto(self, url: str) -> None:
        self.page.goto(url)

    @property
    def url(self) -> str:
        return str(self.page.url)

    def click(self, selector: str) -> None:
        self.page.click(selector)

    def press(self, key: str) -> None:
        self.page.keyboard.press(key)

    def evaluate(self, source: str, arg: Any = None) -> Any:
        return self.page.evaluate(source, arg)

    def wait(self, ms: float) -> None:
        self.page.wait_for_timeout(ms)  # lets Playwright deliver the page's events meanwhile

    def errors(self) -> list[str]:
        errors, self._errors = self._errors, []
        return errors

    def close(self) -> None:
        self.page.close()


class ChromiumPage(PlaywrightPage):
    """Debian's Chromium, headless, launched for this page."""

    def __init__(self) -> None:
        from playwright.sync_api import sync_playwright

        self._playwright = sync_playwright().start()
        self._browser = self._playwright.chromium.launch(
            executable_path=CHROMIUM, args=CHROMIUM_ARGS
        )
        super().__init__(self._browser.new_page(viewport={"width": WIDTH, "height": HEIGHT}))

    def throttle_cpu(self, rate: float) -> None:
        """Run the page's scripts, style and layout ``rate`` times slower (DevTools' CPU
        throttling), as on a slow laptop; 1 for full speed."""
        self._cdp = self.page.context.new_cdp_session(self.page)
        self._cdp.send("Emulation.setCPUThrottlingRate", {"rate": rate})

    def close(self) -> None:
        self._browser.close()
        self._playwright.stop()


class FirefoxPage(EnginePage):
    """Firefox through ``firefox_bridge.mjs``; ``display`` (an X display such as ``":5"``) shows
    it in a real window there, otherwise it runs headless."""

    engine = "firefox"

    def __init__(self, display: str | None = None) -> None:
        headless = display is None
        spec = {"executable": FIREFOX, "headless": headless, "width": WIDTH, "height": HEIGHT}
        env = dict(os.environ)
        if display is not None:
            env["DISPLAY"] = display
        self._bridge = subprocess.Popen(
            ["node", str(BRIDGE), json.dumps(spec)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
            cwd=BRIDGE.parent,
        )
        self.version = str(self._answer())

    def _answer(self) -> Any:
        assert self._bridge.stdout is not None
        line = self._bridge.stdout.readline()
        if not line:
            raise RuntimeError(f"the Firefox bridge exited ({self._bridge.wait()})")
        answer = json.loads(line)
        if not answer["ok"]:
            raise RuntimeError(f"Firefox: {answer['error']}")
        return answer["value"]

    def _call(self, op: str, **fields: Any) -> Any:
        assert self._bridge.stdin is not None
        self._bridge.stdin.write(json.dumps({"op": op, **fields}) + "\n")
        self._bridge.stdin.flush()
        return self._answer()

    def goto(self, url: str) -> None:
        self._call("goto", url=url)

    @property
    def url(self) -> str:
        return str(self._call("url"))

    def click(self, selector: str) -> None:
        self._call("click", selector=selector)

    def press(self, key: str) -> None:
        self._call("press", key=key)

    def evaluate(self, source: str, arg: Any = None) -> Any:
        return self._call("evaluate", source=source, arg=arg)

    def errors(self) -> list[str]:
        return list(self._call("errors"))

    def close(self) -> None:
        try:
            self._call("close")
        finally:
            try:
                self._bridge.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self._bridge.kill()
                self._bridge.wait()
            for pipe in (self._bridge.stdin, self._bridge.stdout):
                if pipe is not None:
                    pipe.close()


# Selenium's names for the keys that are not characters
_SELENIUM_KEYS = {
    "ArrowUp": "ARROW_UP",
    "ArrowDown": "ARROW_DOWN",
    "ArrowLeft": "ARROW_LEFT",
    "ArrowRight": "ARROW_RIGHT",
    "Enter": "ENTER",
    "Escape": "ESCAPE",
    "Tab": "TAB",
}


class WebKitPage(EnginePage):
    """WebKitGTK's MiniBrowser under Debian's WebKitWebDriver, on the X display ``display``."""

    engine = "webkit"

    def __init__(self, display: str) -> None:
        from selenium import webdriver
        from selenium.webdriver.webkitgtk.options import Options
        from selenium.webdriver.webkitgtk.service import Service

        options = Options()
        options.binary_location = WEBKIT_BROWSER
        options.add_argument("--automation")
        options.add_argument(f"--geometry={WIDTH}x{HEIGHT}")
        service = Service(executable_path=WEBKIT_DRIVER, env={**os.environ, "DISPLAY": display})
        with warnings.catch_warnings():
            # Selenium's WebKitGTK driver still builds its connection the way Selenium deprecates
            warnings.filterwarnings("ignore", "setting remote_server_addr", DeprecationWarning)
            self.driver = webdriver.WebKitGTK(options=options, service=service)
        self.driver.set_window_rect(0, 0, WIDTH, HEIGHT)
        self.version = str(self.driver.capabilities.get("browserVersion", "?"))
        self._errors: list[str] = []

    def _collect(self) -> None:
        # errors before a document's first script ran are not seen (the driver reports none)
        self._errors += self.driver.execute_script("return window.__harnessErrors || []")
        self.driver.execute_script("window.__harnessErrors = []")

    def _watch(self) -> None:
        self.driver.execute_script(f"({_COLLECT_ERRORS})()")

    def goto(self, url: str) -> None:
        self.driver.get(url)
        self._watch()

    @property
    def url(self) -> str:
        return str(self.driver.current_url)

    def click(self, selector: str) -> None:
        from selenium.webdriver.common.by import By

        self._collect()
        self.driver.find_element(By.CSS_SELECTOR, selector).click()
        self._watch()

    def press(self, key: str) -> None:
        from selenium.webdriver.common.action_chains import ActionChains
        from selenium.webdriver.common.keys import Keys

        typed = getattr(Keys, _SELENIUM_KEYS[key]) if key in _SELENIUM_KEYS else key
        ActionChains(self.driver).send_keys(typed).perform()

    def evaluate(self, source: str, arg: Any = None) -> Any:
        return self.driver.execute_script(f"return ({source})(arguments[0])", arg)

    def errors(self) -> list[str]:
        self._collect()
        errors, self._errors = self._errors, []
        return errors

    def close(self) -> None:
        self.driver.quit()


@contextmanager
def x_display(server: str = "Xvfb") -> Iterator[str]:
    """A virtual X display of its own (``Xvfb``, or ``Xvnc``, which keeps the keyboard layout
    ``setxkbmap`` sets where Xvfb resets it); yields its name, such as ``":3"``."""
    read, write = os.pipe()
    args = [server, "-displayfd", str(write), "-screen", "0", f"{WIDTH}x{HEIGHT}x24"]
    if server == "Xvnc":
        args = [server, "-displayfd", str(write), "-geometry", f"{WIDTH}x{HEIGHT}", "-depth", "24"]
        args += ["-SecurityTypes", "None", "-localhost", "-rfbport", "-1"]
    process = subprocess.Popen(
        [*args, "-nolisten", "tcp"],
        pass_fds=(write,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.close(write)
    try:
        with os.fdopen(read) as chosen:
            number = chosen.readline().strip()
        if not number:
            raise RuntimeError(f"{server} did not start ({process.wait()})")
        yield f":{number}"
    finally:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()


def missing(engine: str) -> str | None:
    """What this machine lacks to run ``engine``, or None."""
    needs = {
        "chromium": [CHROMIUM],
        "firefox": [FIREFOX, str(BRIDGE.parents[2] / "node_modules" / "puppeteer-core")],
        "webkit": [WEBKIT_DRIVER, WEBKIT_BROWSER, shutil.which("Xvfb") or "Xvfb"],
    }[engine]
    absent = [path for path in needs if not Path(path).exists()]
    return ", ".join(absent) or None


@contextmanager
def open_page(engine: str) -> Iterator[EnginePage]:
    """A desktop-sized window in ``engine`` (one of :data:`ENGINES`)."""
    with display_for(engine) as display:
        page: EnginePage
        if engine == "chromium":
            page = ChromiumPage()
        elif engine == "firefox":
            page = FirefoxPage()
        else:
            assert display is not None
            page = WebKitPage(display)
        try:
            yield page
        finally:
            page.close()


@contextmanager
def display_for(engine: str) -> Iterator[str | None]:
    """The X display ``engine`` needs (WebKitGTK has no headless mode), or None."""
    if engine != "webkit":
        yield None
        return
    with x_display() as display:
        yield display
