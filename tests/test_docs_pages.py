"""The documentation's pages as sources: reference only (no lab-notebook text), one GIF and one
action table per env id, the root files included, and the example pages' code runs."""

from __future__ import annotations

import importlib.util
import re
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import latent_wrappers  # noqa: F401  (registers the latent ids and, through throwing_env, the base ids)
from latent_wrappers.databases import LATEST

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted([ROOT / "README.md", *DOCS.glob("*.md"), *DOCS.glob("*/*.md")])
REPOSITORY = "https://github.com/talos-throwing/talos-throwing"

#: Text that belongs in a lab notebook or the changelog, not on a reference page: issue numbers,
#: review remarks, dates, words about the machines a run happened on, before/after history,
#: and ids or versions that are no longer registered (their history is in CHANGELOG.md).
FORBIDDEN = {
    "an issue number": r"\bissues? #?\d+|issue's|\(#\d+\)",
    "a review remark": r"\breview commit|\bsandbox\b",
    "a date": r"\b20\d\d-[01]\d-[0-3]\d\b",
    "words about our machines": r"this machine|otherwise idle|beside (an)?other runs?|busy cores|quiet cores"
    r"|shared (with|the) (other|\d)|not committed|no device was lent",
    "before/after history": r"\bbefore:|\(v\d, \d+ s\)|first v\d planner|that was aimed for|we could search"
    r"|(?<![\w-])v[01]\b|TalosThrow\w*-v[01]\b",
}


def _load(script: str):
    spec = importlib.util.spec_from_file_location(script, DOCS / f"{script}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[script] = module
    spec.loader.exec_module(module)
    return module


def throwing_ids() -> list[str]:
    return sorted(k for k in gym.registry if k.startswith("throwing/"))


def _name(env_id: str) -> str:
    return env_id.split("/", 1)[1]


def test_the_forbidden_patterns_catch_what_they_name():
    """The patterns are tested on the kinds of text they exist for, and pass reference text."""
    caught = [
        "the issue's bar was 10 cm",
        "see issue 32",
        "1,779 s beside another run on 2 cores",
        "measured on an otherwise idle machine",
        "results are regenerated, not committed",
        "on 2026-12-17",
        "(before: all 300 ended at the torque limit)",
        "the v1 ids",
        "`throwing/TalosThrow-v1`",
        "the 10x that was aimed for",
    ]
    passed = [
        "`CartPole-v1` is refused",
        "`throwing/TalosThrow-v2`",
        "a v2 throw",
        "1.2 cm before the landing",
    ]
    for text in caught:
        assert any(re.search(p, text) for p in FORBIDDEN.values()), text
    for text in passed:
        assert not any(re.search(p, text) for p in FORBIDDEN.values()), text


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_pages_are_reference_only(page):
    hits = []
    for number, line in enumerate(page.read_text().splitlines(), 1):
        for kind, pattern in FORBIDDEN.items():
            if re.search(pattern, line):
                hits.append(f"{page.relative_to(ROOT)}:{number}: {kind}: {line.strip()}")
    assert not hits, "history belongs in CHANGELOG.md, measurements on docs/results.md:\n" + "\n".join(hits)


def test_no_heading_carries_a_run_time():
    for page in PAGES:
        prose = re.sub(r"^```.*?^```$", "", page.read_text(), flags=re.M | re.S)  # not code comments
        for line in prose.splitlines():
            if line.startswith("#"):
                assert not re.search(r"\b\d[\d,.]* ?(s|min|h)\b", line), f"{page.name}: {line}"


def test_changelog_keeps_a_changelog_with_link_references():
    text = (ROOT / "CHANGELOG.md").read_text()
    versions = re.findall(r"^## \[([^\]]+)\]", text, re.M)
    assert versions[0] == "Unreleased", "[Unreleased] comes first"
    for v in versions[1:]:
        assert re.search(rf"^## \[{re.escape(v)}\] - \d{{4}}-\d\d-\d\d$", text, re.M), f"{v} has no date"
    for v in versions:
        assert re.search(rf"^\[{re.escape(v)}\]: {re.escape(REPOSITORY)}/", text, re.M), f"no link for [{v}]"
    assert re.search(
        rf"^\[Unreleased\]: {re.escape(REPOSITORY)}/compare/v{versions[1]}\.\.\.HEAD$", text, re.M
    )
    for section in re.findall(r"^### (.+)$", text, re.M):
        assert section.split(" (")[0] in {"Added", "Changed", "Deprecated", "Removed", "Fixed", "Security"}
    assert "Measured" not in text and "2 cores" not in text, "measurements belong on docs/results.md"


def test_the_repository_url_is_the_same_everywhere():
    import tomllib

    urls = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["urls"]
    assert urls["Repository"] == REPOSITORY
    assert all(u.startswith(REPOSITORY) for u in urls.values())
    citation = (ROOT / "CITATION.cff").read_text()
    assert f'repository-code: "{REPOSITORY}"' in citation
    assert re.search(r"^abstract: ", citation, re.M)
    assert f"url     = {{{REPOSITORY}}}" in (DOCS / "citation.md").read_text()


def test_the_citation_page_includes_the_root_files_and_agrees_with_them():
    citation = (ROOT / "CITATION.cff").read_text()
    page = (DOCS / "citation.md").read_text()
    assert "```{literalinclude} ../CITATION.cff" in page
    assert "```{include} ../CHANGELOG.md" in (DOCS / "changelog.md").read_text()
    version = re.search(r"^version: (\S+)$", citation, re.M)[1]
    title = re.search(r'^title: "(.+)"$', citation, re.M)[1]
    doi = re.search(r'doi: "(.+)"', citation)[1]
    assert f"version = {{{version}}}" in page and f"title   = {{{title}}}" in page and doi in page


def test_every_env_page_shows_its_gif():
    from PIL import Image

    pages = {"index.md": f"images/envs/TalosThrow-{LATEST}.gif"}  # the landing page: the newest id
    pages |= {f"envs/{_name(i)}.md": f"../images/envs/{_name(i)}.gif" for i in throwing_ids()}
    for page, gif in pages.items():
        text = (DOCS / page).read_text()
        assert f"```{{figure}} {gif}\n:alt: " in text, f"{page} does not show {gif} with alt text"
        path = (DOCS / page).parent / gif
        assert path.stat().st_size < 1_000_000, f"{gif}: keep the GIFs under 1 MB"
        with Image.open(path) as image:
            assert image.format == "GIF" and image.n_frames > 10, f"{gif} is not an animation"
            assert image.size == (320, 240)
    assert {p.name for p in (DOCS / "images" / "envs").glob("*.gif")} == {
        f"{_name(i)}.gif" for i in throwing_ids()
    }, "one GIF per registered id, and none for other ids: python docs/make_gifs.py --only ID"


def test_every_env_page_has_its_action_table_made_from_the_layout():
    """The tables are what docs/make_action_tables.py makes now, and the 76-D one is the layout."""
    from throwing_env.env import action_bounds
    from throwing_env.layout import DEFAULT_LAYOUT

    tables = _load("make_action_tables")
    for env_id in throwing_ids():
        page = (DOCS / "envs" / f"{_name(env_id)}.md").read_text()
        assert f"```{{include}} actions/{_name(env_id)}.md\n```" in page, f"{env_id}'s page has no table"
        assert tables.path(env_id).read_text() == tables.table(env_id), (
            f"{tables.path(env_id).name} is out of date: python docs/make_action_tables.py"
        )
    rows = re.findall(
        r"^\| (\d+) \| `(.+?)` \| (\S+) \| (\S+) \| (.+) \|$", tables.table("throwing/TalosThrow-v2"), re.M
    )
    low, high = action_bounds()
    assert [int(r[0]) for r in rows] == list(range(DEFAULT_LAYOUT.size))
    assert tuple(r[1] for r in rows) == DEFAULT_LAYOUT.names
    np.testing.assert_allclose([float(r[2]) for r in rows], low, rtol=1e-3)
    np.testing.assert_allclose([float(r[3]) for r in rows], high, rtol=1e-3)
    assert rows[DEFAULT_LAYOUT.tau][4] == "s" and rows[0][4] == "m"


def _code(page: str) -> str:
    blocks = re.findall(r"^```python\n(.*?)^```$", (DOCS / page).read_text(), re.M | re.S)
    assert blocks, f"{page} has no Python code"
    return "\n".join(blocks)


def test_the_sb3_example_trains_and_evaluates(capsys):
    code = _code("sb3-example.md")
    assert 'PPO("MlpPolicy", env' in code and "RescaleAction(" in code
    assert code.count("BUDGET = 2_000") == 1
    exec(compile(code.replace("BUDGET = 2_000", "BUDGET = 64"), "sb3-example.md", "exec"), {})
    printed = capsys.readouterr().out.splitlines()
    assert len(printed) == 3 and all("error" in line for line in printed), printed


def test_the_own_task_guide_runs(capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # check_env's advice on a non-normalised box, which the page names
        exec(compile(_code("own-task.md"), "own-task.md", "exec"), {"__name__": "own_task"})
    out = capsys.readouterr().out
    demo = float(re.search(r"the demonstration misses the via point by ([\d.]+) m", out)[1])
    best = float(re.search(r"the best of 100 random latent actions misses by ([\d.]+) m", out)[1])
    powered = float(re.search(r"PoWER: best miss ([\d.]+) m", out)[1])
    # the straight line passes 0.2 m under the via point; the latent space and PoWER get close
    assert demo == pytest.approx(0.2, abs=1e-3) and best < demo and powered < demo


def test_the_gif_script_films_every_id_the_right_way():
    """Which ids the CLI films and which the env API does: the step-based ids (the CLI's throw
    refuses them) are exactly those with a max_episode_steps."""
    gifs = _load("make_gifs")
    assert gifs.throwing_ids() == throwing_ids()
    step_based = {i for i in throwing_ids() if gym.spec(i).max_episode_steps is not None}
    assert step_based == {i for i in throwing_ids() if "Joint" in i}
