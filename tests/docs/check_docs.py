#!/usr/bin/env python3
"""Checks the user documentation against the repository it documents.

    check_docs.py REPO_ROOT      check README.md, docs/*.md and the layer tables; exit 1 on a finding
    check_docs.py --self-test    build small broken repositories and check each finding is reported

What it holds (one line per finding, naming the file and line):
  - README.md is a short manual: under README_MAX_LINES lines, and no word of the project's
    development in it (sessions, issue numbers, machine-local paths, load averages, clock times);
  - the user pages docs/*.md (not the lab notebook, docs/experiments.md, which keeps dates and
    commit hashes) carry no session or issue references, machine-local paths, load averages or
    clock times either;
  - every link in README.md resolves to a file or folder inside the repository, and every relative
    link in docs/*.md does too (anchors ignored);
  - docs/architecture.md's layer table and the README's layer list name every folder of src/, and
    every `#include "<layer>/..."` in src/<folder>/ names the folder itself or a layer that the
    architecture table says it may use.
"""
import os
import re
import sys
import tempfile

README_MAX_LINES = 320
NOTEBOOK = "experiments.md"

# Words of the project's development. README: any "session" at all; the pages in docs/ may use the
# word in its ordinary senses (an HTTP session), so there only its development uses are refused.
README_WORDS = [
    (re.compile(r"\bsessions?\b", re.I), "says 'session'"),
    (re.compile(r"\bissues?\s*#?\s*\d+", re.I), "cites an issue number"),
    (re.compile(r"(?<![\w.])#\d+\b"), "cites an issue number"),
    (re.compile(r"/tmp/"), "names a machine-local path (/tmp/)"),
    (re.compile(r"/work/"), "names a machine-local path (/work/)"),
    (re.compile(r"\bload(?: average)?\s+(?:of\s+)?\d", re.I), "quotes a load average"),
    (re.compile(r"\bload average", re.I), "quotes a load average"),
    (re.compile(r"\b\d{1,2}:\d{2}(?::\d{2})?\s*UTC\b"), "quotes a clock time"),
]
DOCS_WORDS = [
    (re.compile(r"\bsessions?\s+\d+", re.I), "cites a session"),
    (re.compile(r"\bsession\s+\d+'s\b|\bsession-\d+", re.I), "cites a session"),
    (re.compile(r"\b(?:this|that|another|other|previous|next|each|later|earlier)\s+sessions?(?:'s)?\b", re.I),
     "narrates a session"),
] + README_WORDS[1:]

LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
REFERENCE_LINK = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+.*)?$")
EXTERNAL = re.compile(r"^[a-z][a-z0-9+.-]*:", re.I)  # http:, https:, mailto:, ...
FOLDER_CELL = re.compile(r"^\|\s*`src/([a-z_]+)/`\s*\|")


def strip_code(lines):
    """Yields (line number, text) outside fenced code blocks; inline code spans blanked."""
    fence = None
    for n, line in enumerate(lines, 1):
        stripped = line.lstrip()
        if fence:
            if stripped.startswith(fence):
                fence = None
            continue
        if stripped.startswith("```") or stripped.startswith("~~~"):
            fence = stripped[:3]
            continue
        yield n, re.sub(r"`[^`]*`", "``", line)


def word_findings(path, rel, rules):
    with open(path, encoding="utf-8") as f:
        lines = f.read().split("\n")
    out = []
    # Code spans and blocks are checked too: a command line with /tmp/ in it is still a machine path.
    for n, line in enumerate(lines, 1):
        for pattern, what in rules:
            m = pattern.search(line)
            if m:
                out.append(f"{rel}:{n}: {what}: '{m.group(0)}'")
                break
    return out


def link_findings(root, path, rel, allow_external):
    with open(path, encoding="utf-8") as f:
        lines = f.read().split("\n")
    base = os.path.dirname(path)
    root_real = os.path.realpath(root)
    out = []
    for n, line in strip_code(lines):
        targets = [m.group(1) for m in LINK.finditer(line)]
        m = REFERENCE_LINK.match(line)
        if m:
            targets.append(m.group(1))
        for target in targets:
            if target.startswith("#"):
                continue  # an anchor in the same page
            if EXTERNAL.match(target):
                if not allow_external:
                    out.append(f"{rel}:{n}: links outside the repository: {target}")
                continue
            file_part = target.split("#", 1)[0].split("?", 1)[0]
            resolved = os.path.realpath(os.path.join(base, file_part))
            if not (resolved == root_real or resolved.startswith(root_real + os.sep)):
                out.append(f"{rel}:{n}: links outside the repository: {target}")
            elif not os.path.exists(resolved):
                out.append(f"{rel}:{n}: broken link: {target} (no such file in the repository)")
    return out


def table_rows(path):
    """{folder: (line number, cells)} of the table rows that start with `src/<folder>/`."""
    rows = {}
    with open(path, encoding="utf-8") as f:
        for n, line in enumerate(f.read().split("\n"), 1):
            m = FOLDER_CELL.match(line)
            if m:
                rows[m.group(1)] = (n, [c.strip() for c in line.strip().strip("|").split("|")])
    return rows


def src_folders(root):
    src = os.path.join(root, "src")
    return sorted(d for d in os.listdir(src) if os.path.isdir(os.path.join(src, d)))


def layer_findings(root):
    out = []
    folders = src_folders(root)
    arch = os.path.join(root, "docs", "architecture.md")
    readme = os.path.join(root, "README.md")
    if not os.path.exists(arch):
        return ["docs/architecture.md: missing (the layer table)"]
    arch_rows = table_rows(arch)
    readme_rows = table_rows(readme)
    for rel, rows in (("docs/architecture.md", arch_rows), ("README.md", readme_rows)):
        for d in folders:
            if d not in rows:
                out.append(f"{rel}: the layer table does not name src/{d}/")
        for d in rows:
            if d not in folders:
                out.append(f"{rel}:{rows[d][0]}: the layer table names src/{d}/, which does not exist")
    # Allowed layers per folder, from the architecture table's third column ("may use").
    order = sorted(arch_rows, key=lambda d: arch_rows[d][0])
    allowed = {}
    for i, d in enumerate(order):
        n, cells = arch_rows[d]
        if len(cells) < 3:
            out.append(f"docs/architecture.md:{n}: the row of src/{d}/ has no 'may use' column")
            continue
        uses = cells[2]
        above = set(order[:i])
        if "every layer above" in uses:
            allowed[d] = above
        else:
            allowed[d] = {w for w in re.findall(r"[a-z_]+", uses) if w in folders}
        for w in sorted(allowed[d] - above):
            out.append(f"docs/architecture.md:{n}: src/{d}/ may use {w}, which is not above it in the table")
    include = re.compile(r'^\s*#\s*include\s+"([a-z_]+)/')
    for d in folders:
        if d not in allowed:
            continue
        for dirpath, _, files in os.walk(os.path.join(root, "src", d)):
            for name in sorted(files):
                if not name.endswith((".h", ".cpp", ".in", ".hpp", ".cc")):
                    continue
                path = os.path.join(dirpath, name)
                with open(path, encoding="utf-8", errors="replace") as f:
                    for n, line in enumerate(f, 1):
                        m = include.match(line)
                        if m and m.group(1) in folders and m.group(1) != d and m.group(1) not in allowed[d]:
                            rel = os.path.relpath(path, root)
                            out.append(f"{rel}:{n}: includes {m.group(1)}/, which src/{d}/ may not use "
                                       f"(docs/architecture.md)")
    return out


def check(root):
    findings = []
    readme = os.path.join(root, "README.md")
    if not os.path.exists(readme):
        return ["README.md: missing"]
    with open(readme, encoding="utf-8") as f:
        count = len(f.read().rstrip("\n").split("\n"))
    if count >= README_MAX_LINES:
        findings.append(f"README.md: {count} lines, the manual must stay under {README_MAX_LINES}")
    findings += word_findings(readme, "README.md", README_WORDS)
    findings += link_findings(root, readme, "README.md", allow_external=False)
    docs = os.path.join(root, "docs")
    for name in sorted(os.listdir(docs)) if os.path.isdir(docs) else []:
        if not name.endswith(".md"):
            continue
        path = os.path.join(docs, name)
        rel = "docs/" + name
        if name != NOTEBOOK:
            findings += word_findings(path, rel, DOCS_WORDS)
        findings += link_findings(root, path, rel, allow_external=True)
    findings += layer_findings(root)
    return findings


def self_test():
    """Each kind of finding must be reported on a repository that has it, and none on a sound one."""
    good_readme = "# Tool\n\nSee [docs](docs/a.md).\n\n| `src/core/` | x | toml++ |\n| `src/data/` | y | core |\n"
    good_arch = ("| folder | owns | may use |\n|---|---|---|\n| `src/core/` | x | |\n"
                 "| `src/data/` | y | core |\n")
    base = {
        "README.md": good_readme,
        "docs/a.md": "# A\n\nBack to [the readme](../README.md), [a folder](../src/), [web](https://example.org).\n",
        "docs/architecture.md": good_arch,
        "docs/experiments.md": "# Notebook\n\n## 2026-01-01 (session 3) — in /tmp/x at load 5.0, 10:00 UTC\n",
        "src/core/a.h": '#include "core/b.h"\n',
        "src/data/a.cpp": '#include "core/a.h"\n#include "data/a.h"\n',
    }
    cases = {
        "sound": ({}, []),
        "long readme": ({"README.md": good_readme + "x\n" * README_MAX_LINES}, ["lines, the manual"]),
        "session in readme": ({"README.md": good_readme + "Built in session 8.\n"}, ["says 'session'"]),
        "issue in readme": ({"README.md": good_readme + "As issue 12 asks.\n"}, ["issue number"]),
        "issue hash in readme": ({"README.md": good_readme + "See #41.\n"}, ["issue number"]),
        "tmp in readme": ({"README.md": good_readme + "`pace demo --out /tmp/s9`\n"}, ["/tmp/"]),
        "load in readme": ({"README.md": good_readme + "load average 4.2\n"}, ["load average"]),
        "utc in readme": ({"README.md": good_readme + "at 08:14 UTC\n"}, ["clock time"]),
        "external link in readme": ({"README.md": good_readme + "[x](https://example.org)\n"},
                                    ["outside the repository"]),
        "link out of the repo": ({"README.md": good_readme + "[d](../shared/design/ARCHITECTURE.md)\n"},
                                 ["outside the repository"]),
        "broken link in readme": ({"README.md": good_readme + "![p](docs/missing.png)\n"}, ["broken link"]),
        "broken link in docs": ({"docs/b.md": "# B\n\n[r](results/none/report.md)\n"}, ["docs/b.md:3: broken link"]),
        "broken reference link": ({"docs/b.md": "# B\n\n[r]: ../nothing.md\n"}, ["broken link"]),
        "session in docs": ({"docs/b.md": "# B\n\nMeasured in session 9.\n"}, ["docs/b.md:3: cites a session"]),
        "narrated session in docs": ({"docs/b.md": "# B\n\nAnother session's build.\n"}, ["narrates a session"]),
        "issue in docs": ({"docs/b.md": "# B\n\n(issue 14)\n"}, ["issue number"]),
        "layer missing from the readme": ({"src/sim/a.h": "\n"}, ["README.md: the layer table does not name src/sim/"]),
        "layer missing from architecture": ({"README.md": good_readme + "| `src/sim/` | z | core |\n",
                                             "src/sim/a.h": "\n"},
                                            ["docs/architecture.md: the layer table does not name src/sim/"]),
        "include against the table": ({"src/core/c.cpp": '#include "data/a.h"\n'},
                                      ["src/core/c.cpp:1: includes data/"]),
        "may use a layer below": ({"docs/architecture.md": good_arch.replace("| `src/core/` | x | |",
                                                                             "| `src/core/` | x | data |")},
                                  ["may use data, which is not above it"]),
    }
    failures = 0
    for name, (changes, expected) in cases.items():
        with tempfile.TemporaryDirectory() as root:
            for rel, text in {**base, **changes}.items():
                path = os.path.join(root, rel)
                os.makedirs(os.path.dirname(path), exist_ok=True)
                with open(path, "w", encoding="utf-8") as f:
                    f.write(text)
            findings = check(root)
            if not expected and findings:
                failures += 1
                print(f"self-test '{name}': expected no finding, got: {findings}")
            for e in expected:
                if not any(e in f for f in findings):
                    failures += 1
                    print(f"self-test '{name}': expected a finding with '{e}', got: {findings}")
    print(f"self-test: {len(cases)} cases, {failures} failures")
    return 1 if failures else 0


def main(argv):
    if argv[1:] == ["--self-test"]:
        return self_test()
    if len(argv) != 2:
        print(__doc__.strip().split("\n\n")[1], file=sys.stderr)
        return 2
    findings = check(argv[1])
    for f in findings:
        print(f)
    print(f"check_docs: {len(findings)} finding(s)")
    return 1 if findings else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
