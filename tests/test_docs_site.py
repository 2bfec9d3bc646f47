"""The documentation site: every env id has its page, every module its API page, and the
built site renders its figures, its env GIFs and API tables in a real browser (slow)."""

from __future__ import annotations

import importlib
import pkgutil
import re
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import gymnasium as gym
import pytest

import latent_wrappers  # noqa: F401  (registers the latent ids and, through throwing_env, the base ids)
from latent_wrappers.databases import LATEST

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PACKAGES = ("throwing_env", "latent_wrappers", "agents", "benchmarks")
CHROMIUM = "/usr/bin/chromium"


def throwing_ids() -> list[str]:
    return sorted(k for k in gym.registry if k.startswith("throwing/"))


def env_page(env_id: str) -> Path:
    return DOCS / "envs" / f"{env_id.split('/', 1)[1]}.md"


def test_every_registered_id_has_an_env_page():
    ids = throwing_ids()
    assert len(ids) >= 7
    index = (DOCS / "envs" / "index.md").read_text()
    for env_id in ids:
        page = env_page(env_id)
        assert page.is_file(), f"{env_id} has no page: write {page.relative_to(ROOT)}"
        text = page.read_text()
        assert text.startswith(f"# `{env_id}`"), f"{page.name} must be titled with the id"
        assert f"../images/envs/{page.stem}.gif" in text, f"{page.name} shows no GIF of its id"
        assert ".. auto" in text, f"{page.name} renders no docstring card"
        assert re.search(rf"^{re.escape(page.stem)}$", index, re.M), f"{page.stem} not in envs/index.md"
    # The index's table has one row per registered id, and its first sentence counts them.
    rows = re.findall(r"^\| \[`(throwing/[^`]+)`\]", index, re.M)
    assert sorted(rows) == ids, "envs/index.md's table must list every registered id once"
    words = (
        "zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen fifteen"
        " sixteen seventeen eighteen nineteen twenty"
    ).split()
    count = re.match(r"# Environments\n\n(\w+) Gymnasium ids", index)
    assert count and words.index(count[1].lower()) == len(ids), "envs/index.md miscounts the ids"


def test_api_reference_lists_every_module():
    listed = set(re.findall(r"^   ([a-z_][\w.]*)$", (DOCS / "api.md").read_text(), re.M))
    modules = set(PACKAGES)
    for name in PACKAGES:
        path = importlib.import_module(name).__path__
        # __main__ is not a module to document: importing it runs the command line.
        found = pkgutil.walk_packages(path, name + ".")
        modules |= {m.name for m in found if not m.name.endswith(".__main__")}
    assert modules - listed == set(), "modules missing from docs/api.md's autosummary lists"
    assert listed - modules == set(), "docs/api.md lists modules that do not exist"


class _Dom(HTMLParser):
    """The parts of a rendered page the test looks at: images, autosummary tables and the
    names in Python object signatures."""

    def __init__(self) -> None:
        super().__init__()
        self.images: list[dict[str, str | None]] = []
        self.tables: list[str] = []
        self.signatures: list[str] = []
        self._in_sig_name = 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        classes = (a.get("class") or "").split()
        if tag == "img":
            self.images.append(a)
        if tag == "table":
            self.tables.append(" ".join(classes))
        if self._in_sig_name:
            self._in_sig_name += 1
        elif tag == "span" and "sig-name" in classes:
            self._in_sig_name = 1

    def handle_endtag(self, tag):
        if self._in_sig_name:
            self._in_sig_name -= 1

    def handle_data(self, data):
        if self._in_sig_name:
            self.signatures.append(data.strip())


@pytest.fixture(scope="module")
def chromium() -> str:
    if shutil.which(CHROMIUM) is None:
        pytest.skip(f"{CHROMIUM} not found: apt-get install -y chromium (Debian's package)")
    return CHROMIUM


@pytest.fixture(scope="module")
def site(chromium, tmp_path_factory) -> Path:
    """The site, built here with warnings as errors (the CI command, into a temporary folder)."""
    pytest.importorskip("sphinx", reason="the docs extra is not installed: pip install -e '.[docs]'")
    pytest.importorskip("furo", reason="the docs extra is not installed: pip install -e '.[docs]'")
    pytest.importorskip("myst_parser", reason="the docs extra is not installed: pip install -e '.[docs]'")
    out = tmp_path_factory.mktemp("site")
    cmd = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html"]
    cmd += ["-d", str(out / "doctrees"), str(DOCS), str(out / "html")]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, f"sphinx-build failed:\n{proc.stderr[-4000:]}"
    return out / "html"


#: Appended to a page's copy: after the page and its images loaded, one ``<img>`` per image
#: of the page, whose attributes say what the browser loaded (``complete``, decoded size).
PROBE = """<script>
window.addEventListener("load", () => {
  const out = document.createElement("div");
  for (const img of Array.from(document.images)) {
    const probe = document.createElement("img");
    probe.setAttribute("data-probe", img.getAttribute("src"));
    probe.setAttribute("data-loaded", img.complete && img.naturalWidth > 0 ? "yes" : "no");
    probe.setAttribute("data-size", img.naturalWidth + "x" + img.naturalHeight);
    out.appendChild(probe);
  }
  document.body.appendChild(out);
});
</script>"""


def render(page: Path, profile: Path) -> _Dom:
    """The DOM of ``page`` after headless Chromium loaded it (scripts run, theme applied)."""
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
    cmd += ["--disable-component-update", "--disable-sync", "--no-first-run", "--virtual-time-budget=10000"]
    cmd += [f"--user-data-dir={profile}", "--dump-dom", page.as_uri()]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "</html>" in proc.stdout, f"chromium failed:\n{proc.stderr[-2000:]}"
    dom = _Dom()
    dom.feed(proc.stdout)
    return dom


def assert_figure(dom: _Dom, page: Path, name: str) -> None:
    shown = [img for img in dom.images if (img.get("src") or "").endswith(name)]
    assert shown, f"{page.name} renders no <img> of {name}: {dom.images}"
    for img in shown:
        assert (page.parent / img["src"]).resolve().is_file(), f"{img['src']} is not in the build"
        assert img.get("alt"), f"{page.name}: the figure has no alt text"


def assert_animation_loads(page: Path, name: str, profile: Path) -> None:
    """Chromium loads and decodes the GIF ``name`` on ``page`` (a copy of it with PROBE), and the
    file it loads is an animation."""
    from PIL import Image

    probed = page.with_name(f"probe-{page.name}")
    probed.write_text(page.read_text().replace("</body>", PROBE + "</body>"))
    dom = render(probed, profile)
    shown = [img for img in dom.images if (img.get("data-probe") or "").endswith(name)]
    assert shown, f"{page.name}: no image {name} in the loaded page: {dom.images}"
    for img in shown:
        assert img["data-loaded"] == "yes", f"{page.name}: chromium did not load {img['data-probe']}"
        with Image.open(page.parent / img["data-probe"]) as gif:
            assert gif.n_frames > 10 and img["data-size"] == "x".join(map(str, gif.size)), img


@pytest.mark.slow
def test_site_renders_in_chromium(site, tmp_path):
    landing = site / "index.html"
    dom = render(landing, tmp_path / "profile")
    assert_figure(dom, landing, f"TalosThrow-{LATEST}.gif")
    assert_animation_loads(landing, f"TalosThrow-{LATEST}.gif", tmp_path / "profile")

    for name, last_action in (
        ("TalosThrow-v2", "w_rot_y[24]"),
        ("TalosThrowJointResidualRealityGap-v2", "arm_left_7_joint"),
    ):
        env = site / "envs" / f"{name}.html"
        dom = render(env, tmp_path / "profile")
        assert_figure(dom, env, f"{name}.gif")
        assert_animation_loads(env, f"{name}.gif", tmp_path / "profile")
        assert (
            len(dom.tables) >= 2
            and f'<code class="docutils literal notranslate"><span class="pre">{last_action}</span></code>'
            in env.read_text()
        ), f"{name}: the action table is not rendered"
    assert "TalosThrowEnv" in render(site / "envs" / "TalosThrow-v2.html", tmp_path / "profile").signatures, (
        "the env page renders no docstring card (class signature)"
    )

    for page, text in (
        ("cli.html", "talos-throw throw [-h] --target D H"),
        ("changelog.html", "Unreleased"),
        ("citation.html", "@software"),
    ):
        shown = re.sub(r"<[^>]+>", "", (site / page).read_text())  # the text, without highlighting
        assert text in shown, f"{page} lacks {text!r}"

    api = site / "api.html"
    dom = render(api, tmp_path / "profile")
    assert any("autosummary" in t for t in dom.tables), "the API page renders no autosummary table"
    module = site / "generated" / "throwing_env.env.html"
    assert module.is_file()
    dom = render(module, tmp_path / "profile")
    assert {"TalosThrowEnv", "default_throw", "action_bounds"} <= set(dom.signatures)
