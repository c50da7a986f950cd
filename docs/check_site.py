"""Check the built documentation as a reader sees it: offline, in headless Chromium.

    python docs/check_site.py [docs/_build/html] [--screenshots DIR] [--chromium PATH]

``nox -s docs`` runs it after the build. First, without a browser, every page is read for its
links and references: each internal link must point to a file that exists and to an anchor that
exists in it, each script, style or image a page loads must exist, and no page or stylesheet may
reference a remote script, style or font.

Then every page is opened from its file:// URL in headless Chromium, with the network switched
off, at a laptop's width (1366 x 900), and a page fails when

* an equation is left as TeX: an element of class ``math`` that MathJax did not typeset (or
  typeset as an error), or text such as ``\\frac``, ``\\(``, ``\\[`` or ``$$`` outside code;
* an image is broken (``naturalWidth == 0``), or a local script, style or image fails to load;
* something is cut off: an element that hides its overflow (``hidden``, ``clip``) holds content
  wider than its box, a listing spills out of its box, or a line of a numbered (or plain-text)
  listing runs past the edge of the listing; those must wrap, scrolling sideways is not enough
  for them (other code blocks may scroll: ``overflow: auto``);
* a table is cramped: a cell of 60 characters or more whose text is narrower than 9 em (some
  18 characters a line, two or three words), or a row taller than the screen;
* the page asks for anything that is not a local file (a script, style or font from a CDN);
* a script throws.

Without Chromium the browser part is skipped, loudly, with how to install it (the first part
still runs). Screenshots for a person to look at go to ``_build/screenshots/`` (beside the HTML):
the index (1440 x 900), the Fig. 6 page and the verdict table page (in full, 1440 px wide).

Chromium is driven through its DevTools protocol over a pipe (``--remote-debugging-pipe``):
no port is opened and nothing is installed besides the browser; only the standard library.
Exit status: 0 when every check passed (or passed with the browser part skipped), 1 when one
failed, 2 when Chromium could not be started or stopped answering.
"""

from __future__ import annotations

import argparse
import base64
import fcntl
import json
import os
import re
import select
import shutil
import subprocess
import sys
import tempfile
import time
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

HERE = Path(__file__).resolve().parent
CHROMIUM_CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
    "--disable-extensions",
    "--no-default-browser-check",
    "--mute-audio",
    # No name resolves: even on a machine with a network, a page cannot reach one.
    "--host-resolver-rules=MAP * ~NOTFOUND",
    "--remote-debugging-pipe",
]
CHECK_SIZE = (1366, 900)  # the narrower laptop screen: the checks run there
SHOT_SIZE = (1440, 900)  # the screenshots
# page -> full page (True) or the first screen only
SCREENSHOTS = {"index.html": False, "figures/fig06.html": True, "replication.html": True}
MAX_SHOT_HEIGHT = 16000  # Chromium draws no taller bitmap in one piece
LOCAL_SCHEMES = {"file", "data", "blob", "about"}
PAGE_TIMEOUT = 60.0

INSTALL_HINT = (
    "install Chromium: `sudo apt-get install chromium` on Debian or Ubuntu\n"
    "(as root: `apt-get install chromium`), or name a Chromium or Chrome with --chromium PATH\n"
    "or the CHROMIUM environment variable"
)


# --- what runs in the page -------------------------------------------------------------------
# One async function, evaluated after the load event; it returns the problems it saw as strings.
PAGE_CHECK = r"""
(async () => {
  const problems = [];
  const short = (s, n = 90) => { s = (s || "").replace(/\s+/g, " ").trim();
                                return s.length > n ? s.slice(0, n - 1) + "…" : s; };
  const where = (el) => {
    let path = [];
    for (let e = el; e && e.nodeType === 1 && path.length < 4; e = e.parentElement) {
      let part = e.tagName.toLowerCase();
      if (e.id) { part += "#" + e.id; path.unshift(part); break; }
      const cls = [...e.classList].slice(0, 2).join(".");
      if (cls) part += "." + cls;
      path.unshift(part);
    }
    return path.join(" > ");
  };
  // MathJax: wait for its first typesetting (the page may load it with `defer`).
  const mj = window.MathJax;
  if (mj && mj.startup && mj.startup.promise) {
    try { await mj.startup.promise; } catch (e) { problems.push("MathJax failed: " + e); }
  }
  // Images: lazy ones are asked for now; wait for each to load or fail (10 s at most).
  const imgs = [...document.images];
  imgs.forEach((img) => { if (img.loading === "lazy") img.loading = "eager"; });
  await Promise.all(imgs.map((img) => img.complete ? null : new Promise((done) => {
    img.addEventListener("load", done, { once: true });
    img.addEventListener("error", done, { once: true });
    setTimeout(done, 10000);
  })));
  if (document.fonts) await document.fonts.ready;

  for (const img of imgs) {
    if (!img.complete || img.naturalWidth === 0)
      problems.push(`broken image: ${img.getAttribute("src")}`);
  }

  // Equations: every element Sphinx marked as math must hold a typeset MathJax container.
  const maths = [...document.querySelectorAll(".math")];
  const typeset = maths.filter((m) => m.querySelector("mjx-container")).length;
  if (maths.length && typeset < maths.length) {
    const loaded = !!(mj && mj.startup);
    problems.push(`${maths.length - typeset} of ${maths.length} equations not typeset`
      + (loaded ? "" : " (MathJax did not load)") + `; first: ${short(
        maths.find((m) => !m.querySelector("mjx-container")).textContent)}`);
  }
  for (const err of document.querySelectorAll("mjx-merror, [data-mjx-error]"))
    problems.push(`TeX error in an equation: ${short(err.getAttribute("data-mjx-error")
      || err.textContent)}`);

  // Raw TeX in the text a reader sees, outside code, listings and the typeset math.
  const skip = "pre, code, kbd, samp, script, style, textarea, noscript, mjx-container, "
    + ".highlight, .linenos, [hidden], [aria-hidden=true]";
  const commands = "frac|sqrt|begin|end|left|right|mathrm|mathbf|text|operatorname|sum|"
    + "alpha|gamma|delta|sigma|theta|pi";
  const tex = new RegExp(String.raw`\\\(|\\\)|\\\[|\\\]|\$\$|\\(?:${commands})\b`);
  const walker = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
  let rawTex = 0, firstTex = "";
  for (let node = walker.nextNode(); node; node = walker.nextNode()) {
    const parent = node.parentElement;
    if (!parent || parent.closest(skip)) continue;
    if (tex.test(node.nodeValue)) { rawTex++; if (!firstTex) firstTex = short(node.nodeValue); }
  }
  if (rawTex) problems.push(`raw TeX in ${rawTex} text node(s); first: ${firstTex}`);

  // Clipping: inside the article, no element that hides its overflow may be wider than its
  // box; a listing (pre) either fits, wraps, or scrolls.
  const main = document.querySelector("[role=main]") || document.querySelector("main")
    || document.body;
  const clipped = [];
  for (const el of main.querySelectorAll("*")) {
    if (el.closest("mjx-container")) continue;
    const cs = getComputedStyle(el);
    if (cs.display === "none" || cs.visibility === "hidden" || el.clientWidth === 0) continue;
    const over = el.scrollWidth - el.clientWidth;
    if (over <= 1) continue;
    const ox = cs.overflowX;
    const isPre = el.tagName === "PRE";
    if (ox === "hidden" || ox === "clip") {
      clipped.push(`${isPre ? "listing" : "element"} ${where(el)} is cut: ${el.scrollWidth} px`
        + ` of content in ${el.clientWidth} px (overflow ${ox}): ${short(el.textContent, 60)}`);
    } else if (isPre && ox === "visible") {
      clipped.push(`listing ${where(el)} spills out of its box: ${el.scrollWidth} px of content`
        + ` in ${el.clientWidth} px: ${short(el.textContent, 60)}`);
    }
  }
  // A long listing line that runs past the visible part of its column (a parent cuts it).
  for (const pre of main.querySelectorAll("pre")) {
    const box = pre.getBoundingClientRect();
    for (let p = pre.parentElement; p && p !== main.parentElement; p = p.parentElement) {
      const ox = getComputedStyle(p).overflowX;
      if (ox === "visible") continue;
      if (ox !== "hidden" && ox !== "clip") break;  // the first box that can scroll: fine
      const pbox = p.getBoundingClientRect();
      if (box.right > pbox.right + 1 || box.left < pbox.left - 1)
        clipped.push(`listing ${where(pre)} reaches past ${where(p)}, which cuts it:`
          + ` ${Math.round(box.right - pbox.right)} px hidden`);
      break;
    }
  }
  // A numbered listing (or a plain-text one) is read line by line against the code table: every
  // line must show within the listing's box, wrapped if need be; scrolling sideways is not
  // enough (the scroll bar is easy to miss, and a printed page has none).
  for (const pre of main.querySelectorAll("pre")) {
    if (!pre.querySelector(".linenos") && !pre.closest(".highlight-text")) continue;
    const box = pre.getBoundingClientRect();
    const edge = box.left + pre.clientLeft + pre.clientWidth + 1;
    const cut = [];
    const walker = document.createTreeWalker(pre, NodeFilter.SHOW_TEXT);
    const range = document.createRange();
    let line = 1;
    for (let node = walker.nextNode(); node; node = walker.nextNode()) {
      const text = node.nodeValue;
      let from = 0;
      while (from <= text.length) {
        const to = text.indexOf("\n", from) === -1 ? text.length : text.indexOf("\n", from);
        if (to > from) {
          range.setStart(node, from);
          range.setEnd(node, to);
          const right = Math.max(...[...range.getClientRects()].map((r) => r.right), -Infinity);
          if (right > edge && cut[cut.length - 1] !== line) cut.push(line);
        }
        if (to === text.length) break;
        line++;
        from = to + 1;
      }
    }
    if (cut.length)
      clipped.push(`listing ${where(pre)}: line${cut.length > 1 ? "s" : ""} ${cut.join(", ")}`
        + ` run${cut.length > 1 ? "" : "s"} past the edge of its ${Math.round(box.width)} px box`
        + ` (overflow ${getComputedStyle(pre).overflowX}; a listing must wrap)`);
  }
  problems.push(...clipped.slice(0, 8));
  if (clipped.length > 8) problems.push(`... and ${clipped.length - 8} more cut elements`);

  // Tables: long cells drawn narrow, rows taller than the screen.
  let cramped = 0, firstCramped = "", tall = 0, firstTall = "";
  // (Not the layout tables of the general index.)
  const content = (el) => !el.closest("table[class*=index]");
  for (const cell of [...main.querySelectorAll("td, th")].filter(content)) {
    const text = cell.innerText.trim();
    if (text.length < 60) continue;
    const cs = getComputedStyle(cell);
    const em = parseFloat(cs.fontSize);
    const width = cell.clientWidth - parseFloat(cs.paddingLeft) - parseFloat(cs.paddingRight);
    if (width < 9 * em) {
      cramped++;
      if (!firstCramped) firstCramped = `${Math.round(width)} px (${(width / em).toFixed(1)} em)`
        + ` for ${short(text, 50)}`;
    }
  }
  for (const row of [...main.querySelectorAll("tr")].filter(content)) {
    const h = row.getBoundingClientRect().height;
    if (h > window.innerHeight) {
      tall++;
      if (!firstTall) firstTall = `${Math.round(h)} px: ${short(row.innerText, 50)}`;
    }
  }
  if (cramped) problems.push(`cramped table: ${cramped} long cell(s) narrower than 9 em;`
    + ` first: ${firstCramped}`);
  if (tall) problems.push(`${tall} table row(s) taller than the screen (${window.innerHeight}`
    + ` px); first: ${firstTall}`);

  return { problems, equations: maths.length, images: imgs.length,
           listings: main.querySelectorAll("pre").length };
})()
"""


# --- the DevTools protocol over a pipe ----------------------------------------------------------


class BrowserError(RuntimeError):
    """Chromium could not be started, or stopped answering."""


class Chromium:
    """A headless Chromium, spoken to over ``--remote-debugging-pipe`` (fds 3 and 4)."""

    def __init__(self, executable: str, profile: Path, log: Path) -> None:
        to_browser = os.pipe()
        from_browser = os.pipe()

        def give_fds() -> None:  # in the child: its fd 3 reads commands, fd 4 writes answers
            read = fcntl.fcntl(to_browser[0], fcntl.F_DUPFD, 10)
            write = fcntl.fcntl(from_browser[1], fcntl.F_DUPFD, 10)
            os.dup2(read, 3)
            os.dup2(write, 4)

        width, height = CHECK_SIZE
        self._log = open(log, "wb")  # noqa: SIM115 (closed in close())
        self.proc = subprocess.Popen(
            [
                executable,
                *CHROMIUM_FLAGS,
                f"--user-data-dir={profile}",
                f"--window-size={width},{height}",
                "about:blank",
            ],
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=self._log,
            preexec_fn=give_fds,  # noqa: PLW1509 (no threads here)
            close_fds=False,
        )
        os.close(to_browser[0])
        os.close(from_browser[1])
        self._out = to_browser[1]
        self._in = from_browser[0]
        self._buffer = b""
        self._next_id = 0
        self.events: list[dict] = []

    def _read_message(self, deadline: float) -> dict:
        while b"\0" not in self._buffer:
            left = deadline - time.monotonic()
            if left <= 0:
                raise BrowserError("Chromium did not answer in time")
            ready, _, _ = select.select([self._in], [], [], left)
            if ready:
                chunk = os.read(self._in, 1 << 20)
                if not chunk:
                    raise BrowserError(f"Chromium closed the pipe (exit {self.proc.poll()})")
                self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(message)

    def send(
        self, method: str, params: dict | None = None, session: str | None = None, timeout=30.0
    ) -> dict:
        """Send one command and return its result; events that arrive meanwhile are kept."""
        self._next_id += 1
        message: dict = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = session
        os.write(self._out, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            answer = self._read_message(deadline)
            if answer.get("id") == self._next_id:
                if "error" in answer:
                    raise BrowserError(f"{method}: {answer['error'].get('message')}")
                return answer.get("result", {})
            if "method" in answer:
                self.events.append(answer)

    def wait_event(self, method: str, session: str, timeout: float) -> dict:
        deadline = time.monotonic() + timeout
        while True:
            for i, event in enumerate(self.events):
                if event["method"] == method and event.get("sessionId") == session:
                    return self.events.pop(i)
            answer = self._read_message(deadline)
            if "method" in answer:
                self.events.append(answer)

    def close(self) -> None:
        try:
            if self.proc.poll() is None:
                try:
                    self.send("Browser.close", timeout=5)
                except (BrowserError, OSError):
                    pass
                try:
                    self.proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait()
        finally:
            for fd in (self._out, self._in):
                try:
                    os.close(fd)
                except OSError:
                    pass
            self._log.close()


class Tab:
    """One page target of the browser, offline, at a given size."""

    def __init__(self, browser: Chromium) -> None:
        self.browser = browser
        target = browser.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        self.session = browser.send("Target.attachToTarget", {"targetId": target, "flatten": True})[
            "sessionId"
        ]
        for domain in ("Page", "Network", "Runtime"):
            self.send(f"{domain}.enable")
        self.send(
            "Network.emulateNetworkConditions",
            {"offline": True, "latency": 0, "downloadThroughput": -1, "uploadThroughput": -1},
        )
        self.resize(*CHECK_SIZE)

    def send(self, method: str, params: dict | None = None, timeout: float = 30.0) -> dict:
        return self.browser.send(method, params, self.session, timeout)

    def resize(self, width: int, height: int) -> None:
        self.send(
            "Emulation.setDeviceMetricsOverride",
            {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False},
        )

    def _drain(self) -> list[dict]:
        mine = [e for e in self.browser.events if e.get("sessionId") == self.session]
        self.browser.events = [e for e in self.browser.events if e.get("sessionId") != self.session]
        return mine

    def open(self, url: str) -> tuple[dict, list[str]]:
        """Load ``url``, run the page check; return its result and the page's request problems."""
        self._drain()
        navigated = self.send("Page.navigate", {"url": url})
        if navigated.get("errorText"):
            return {"problems": [f"cannot open the page: {navigated['errorText']}"]}, []
        self.browser.wait_event("Page.loadEventFired", self.session, PAGE_TIMEOUT)
        evaluated = self.send(
            "Runtime.evaluate",
            {"expression": PAGE_CHECK, "awaitPromise": True, "returnByValue": True},
            timeout=PAGE_TIMEOUT,
        )
        if "exceptionDetails" in evaluated:
            details = evaluated["exceptionDetails"]
            text = details.get("exception", {}).get("description") or details.get("text")
            raise BrowserError(f"the page check itself failed on {url}: {text}")
        result = evaluated["result"]["value"]
        return result, self._request_problems(self._drain())

    @staticmethod
    def _request_problems(events: list[dict]) -> list[str]:
        problems = []
        urls = {}
        for event in events:
            method, params = event["method"], event.get("params", {})
            if method == "Network.requestWillBeSent":
                url = params["request"]["url"]
                urls[params["requestId"]] = url
                if urlsplit(url).scheme not in LOCAL_SCHEMES:
                    problems.append(f"asks the network for {url[:120]}")
            elif method == "Network.loadingFailed":
                url = urls.get(params["requestId"], "?")
                if urlsplit(url).scheme in LOCAL_SCHEMES and not params.get("canceled"):
                    problems.append(f"failed to load {url[:120]} ({params.get('errorText')})")
            elif method == "Runtime.exceptionThrown":
                details = params["exceptionDetails"]
                text = details.get("exception", {}).get("description") or details.get("text")
                problems.append(f"script error: {str(text).splitlines()[0][:160]}")
        return problems

    def screenshot(self, path: Path, full_page: bool) -> tuple[int, int]:
        width, height = SHOT_SIZE
        self.resize(width, height)
        time.sleep(0.3)  # let the layout settle at the new width
        if full_page:  # a window as tall as the page: the sidebars are drawn down its length
            metrics = self.send("Page.getLayoutMetrics")
            content = metrics.get("cssContentSize") or metrics["contentSize"]
            height = min(int(content["height"]) + 1, MAX_SHOT_HEIGHT)
            self.resize(width, height)
            time.sleep(0.3)
        shot = self.send("Page.captureScreenshot", {"format": "png"}, timeout=PAGE_TIMEOUT)
        path.write_bytes(base64.b64decode(shot["data"]))
        self.resize(*CHECK_SIZE)
        return width, height


# --- the checks that need no browser ------------------------------------------------------------


class _Page(HTMLParser):
    """The ids, links and remote resources of one HTML file."""

    RESOURCE_ATTRS = {
        "script": "src",
        "img": "src",
        "iframe": "src",
        "source": "src",
        "audio": "src",
        "video": "src",
        "embed": "src",
        "object": "data",
    }

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.ids: set[str] = set()
        self.links: list[str] = []
        self.resources: list[str] = []  # the local files the page loads: scripts, styles, images
        self.remote: list[str] = []
        self._in_style = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: v or "" for k, v in attrs}
        for key in ("id", "name") if tag == "a" else ("id",):
            if a.get(key):
                self.ids.add(a[key])
        if tag == "a" and "href" in a:
            self.links.append(a["href"])
        if tag == "link" and a.get("href"):
            rel = a.get("rel", "").lower()
            if rel in {"stylesheet", "icon", "shortcut icon", "preload", "modulepreload"}:
                self.resources.append(a["href"])
            if _is_remote(a["href"]) and rel not in {"canonical", "alternate", "license"}:
                self.remote.append(f"<link rel={rel}> {a['href']}")
        attr = self.RESOURCE_ATTRS.get(tag)
        if attr and a.get(attr):
            self.resources.append(a[attr])
            if _is_remote(a[attr]):
                self.remote.append(f"<{tag}> {a[attr]}")
        self.remote += [f"style {u}" for u in _css_remote(a.get("style", ""))]
        self._in_style = tag == "style"

    def handle_endtag(self, tag: str) -> None:
        if tag == "style":
            self._in_style = False

    def handle_data(self, data: str) -> None:
        if self._in_style:
            self.remote += [f"<style> {u}" for u in _css_remote(data)]


def _is_remote(url: str) -> bool:
    url = url.strip()
    return url.startswith("//") or urlsplit(url).scheme in {"http", "https", "ws", "wss", "ftp"}


CSS_URL = re.compile(r"""url\(\s*['"]?([^'")\s]+)|@import\s+['"]([^'"]+)""", re.IGNORECASE)


def _css_remote(css: str) -> list[str]:
    return [u for m in CSS_URL.finditer(css) for u in m.groups() if u and _is_remote(u)]


def static_checks(html: Path) -> tuple[dict[str, list[str]], int]:
    """Internal links and remote references of every page and stylesheet, without a browser."""
    parsed: dict[Path, _Page] = {}

    def page_of(path: Path) -> _Page:
        if path not in parsed:
            parsed[path] = _Page()
            parsed[path].feed(path.read_text(encoding="utf-8", errors="replace"))
        return parsed[path]

    for path in site_pages(html):
        page_of(path.resolve())
    problems: dict[str, list[str]] = {}
    links = 0
    for path, page in list(parsed.items()):
        found = [f"references a remote resource: {r}" for r in page.remote]
        for src in page.resources:
            parts = urlsplit(src)
            if parts.scheme or src.startswith("//"):
                continue
            if not (path.parent / unquote(parts.path)).is_file():
                found.append(f"missing file: {src}")
        for href in page.links:
            parts = urlsplit(href)
            if parts.scheme or href.startswith("//"):
                continue  # an outside link (the paper, a DOI) or mailto:; not followed offline
            links += 1
            target = (path.parent / unquote(parts.path)).resolve() if parts.path else path
            if target.is_dir():
                target = target / "index.html"
            if not target.is_file():
                found.append(f"broken link: {href} (no file {_rel(target, html)})")
                continue
            anchor = unquote(parts.fragment)
            if anchor and target.suffix == ".html" and anchor not in page_of(target).ids:
                found.append(f"broken link: {href} (no anchor #{anchor} in {_rel(target, html)})")
        if found:
            problems[_rel(path, html)] = found
    for css in sorted(html.rglob("*.css")):
        remote = _css_remote(css.read_text(encoding="utf-8", errors="replace"))
        if remote:
            problems[_rel(css, html)] = [f"stylesheet references {u}" for u in remote]
    return problems, links


def _shot_path(shots: Path, page: str) -> Path:
    """``figures/fig06.html`` -> ``<shots>/figures-fig06.png``."""
    return shots / (page.replace("/", "-").removesuffix(".html") + ".png")


def site_pages(html: Path) -> list[Path]:
    """The pages, not the theme's template fragments that Sphinx copies into ``_static/``."""
    return sorted(p for p in html.rglob("*.html") if p.relative_to(html).parts[0] != "_static")


def _rel(path: Path, root: Path) -> str:
    try:
        return path.resolve().relative_to(root.resolve()).as_posix()
    except ValueError:
        return str(path)


# --- the run ------------------------------------------------------------------------------------


def find_chromium(given: str | None) -> str | None:
    """The browser named by ``--chromium`` or ``$CHROMIUM`` (it must exist), or one found."""
    given = given or os.environ.get("CHROMIUM")
    if given:
        found = shutil.which(given)
        if found is None:
            raise BrowserError(f"no browser at {given!r}")
        return found
    for name in [*CHROMIUM_CANDIDATES, "/usr/bin/chromium"]:
        if found := shutil.which(name):
            return found
    return None


def browser_checks(
    chromium: str, html: Path, shots: Path
) -> tuple[dict[str, list[str]], dict[str, int], list[str]]:
    pages = site_pages(html)
    problems: dict[str, list[str]] = {}
    totals = {"pages": 0, "equations": 0, "images": 0, "listings": 0}
    written = []
    shots.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="pisrl-docs-chromium-") as tmp:
        browser = Chromium(chromium, Path(tmp) / "profile", Path(tmp) / "chromium.log")
        try:
            try:
                tab = Tab(browser)
            except BrowserError as error:
                log = (Path(tmp) / "chromium.log").read_text(errors="replace")[-2000:]
                raise BrowserError(f"{error}\n{log}") from error
            for page in pages:
                name = _rel(page, html)
                result, requests = tab.open(page.resolve().as_uri())
                totals["pages"] += 1
                for key in ("equations", "images", "listings"):
                    totals[key] += result.get(key, 0)
                found = result["problems"] + requests
                if found:
                    problems[name] = found
                if name in SCREENSHOTS:
                    out = _shot_path(shots, name)
                    width, height = tab.screenshot(out, SCREENSHOTS[name])
                    written.append(f"{_rel(out, html.parent)} ({width} x {height})")
        finally:
            browser.close()
    return problems, totals, written


def _once(found: list[str]) -> list[str]:
    """Each problem once, in order, with how many times it was seen when more than once."""
    seen: dict[str, int] = {}
    for problem in found:
        seen[problem] = seen.get(problem, 0) + 1
    return [p if n == 1 else f"{p} ({n} times)" for p, n in seen.items()]


def report(title: str, problems: dict[str, list[str]]) -> int:
    problems = {page: _once(found) for page, found in problems.items()}
    count = sum(len(v) for v in problems.values())
    for page, found in problems.items():
        print(f"  {page}")
        for problem in found:
            print(f"    - {problem}")
    print(f"{title}: {count} problem(s) on {len(problems)} page(s)")
    return count


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("html", nargs="?", type=Path, default=HERE / "_build" / "html")
    parser.add_argument("--screenshots", type=Path, help="default: <html>/../screenshots")
    parser.add_argument("--chromium", help="the browser's executable (default: chromium)")
    parser.add_argument(
        "--require-browser", action="store_true", help="fail, not skip, without Chromium"
    )
    args = parser.parse_args(argv)
    html: Path = args.html.resolve()
    if not (html / "index.html").is_file():
        print(f"docs check: no built site at {html} (run `nox -s docs` first)", file=sys.stderr)
        return 1
    shots = (args.screenshots or html.parent / "screenshots").resolve()
    started = time.monotonic()

    print(f"docs check: links and remote references of {html}")
    static, links = static_checks(html)
    failed = report(f"docs check (links, {links} internal links; remote references)", static)

    try:
        chromium = find_chromium(args.chromium)
    except BrowserError as error:
        print(f"docs check: {error}; {INSTALL_HINT}", file=sys.stderr)
        return 2
    if chromium is None:
        for name in SCREENSHOTS:  # none of an earlier run is left to be taken for this one's
            _shot_path(shots, name).unlink(missing_ok=True)
        bar = "!" * 78
        print(f"\n{bar}\ndocs check: the browser part is SKIPPED: no Chromium was found.")
        print("The equations, images, listings and tables were NOT checked in a browser.")
        print(f"To check them, {INSTALL_HINT}.\n{bar}")
        verdict = "FAILED" if failed or args.require_browser else "passed the link checks only"
        print(f"docs check {verdict}: {failed} problem(s); browser part SKIPPED (no Chromium)")
        return 1 if failed or args.require_browser else 0

    print(f"\ndocs check: every page in {chromium}, offline, at {CHECK_SIZE[0]} x {CHECK_SIZE[1]}")
    try:
        problems, totals, written = browser_checks(chromium, html, shots)
    except (BrowserError, OSError) as error:
        print(f"docs check: Chromium failed: {error}", file=sys.stderr)
        return 2
    failed += report(
        f"docs check (browser: {totals['pages']} pages, {totals['equations']} equations,"
        f" {totals['images']} images, {totals['listings']} listings)",
        problems,
    )
    for shot in written:
        print(f"docs check: screenshot {shot}")
    verdict = "FAILED" if failed else "passed"
    print(f"docs check {verdict}: {failed} problem(s), {time.monotonic() - started:.0f} s")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
