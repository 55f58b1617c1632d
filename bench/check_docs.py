#!/usr/bin/env python3
"""Fails when a command quoted in README.md or docs/*.md no longer parses.

A reader copies the commands in the docs; a removed flag or a renamed
subcommand there wastes their first hour. So every command in a code span
or block is checked against the tree and the built binary:

  salam SUB [SUB2] --flag …        SUB exists (`salam SUB --help` exits 0) and
                                   each --flag appears in that --help (or, for
                                   a hidden flag, `salam SUB --flag --help` is
                                   not a usage error)
  cargo … -p CRATE [--test|--bench|--example NAME] [-- salam args]
                                   CRATE is a workspace package and NAME one of
                                   its targets; `cargo run -p salam -- ARGS` is
                                   checked as `salam ARGS`
  python3 bench/X.py --flag …      the script exists and each --flag is in it
  bash bench/X.sh / bench/X.sh     the script exists

Paths quoted in code (crates/…, web/…, docs/…, ../shared/… and the other
top-level folders) and relative link targets must exist too.

And every section of README.md and docs/*.md that quotes a
measurement (a number in %, kbit/s, frames/s, ms or µs) must carry a date
(YYYY-MM-DD) in itself or in a section above it. A section whose numbers are
settings, not measurements, says so with <!-- check_docs: no measurements -->.

Usage: python3 bench/check_docs.py [FILE.md …]   (default: README.md docs/*.md)
       python3 bench/check_docs.py --self-test   (the checker catches stale commands)
The binary is $SALAM_BIN, else target/debug/salam. Exit 0: all commands parse;
1: each stale command is listed as FILE:LINE: command: reason; 2: no binary.
"""
import glob
import os
import re
import shlex
import subprocess
import sys

ROOT = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
SALAM_NAMES = ("salam", "target/release/salam", "target/debug/salam")
_help_cache = {}


def salam_bin():
    path = os.environ.get("SALAM_BIN") or os.path.join(ROOT, "target/debug/salam")
    return path if os.path.isabs(path) else os.path.join(ROOT, path)


def salam_help(words):
    """`salam WORDS --help`'s text, or None when that subcommand does not exist."""
    key = tuple(words)
    if key not in _help_cache:
        r = subprocess.run([salam_bin(), *words, "--help"], capture_output=True, text=True)
        _help_cache[key] = r.stdout if r.returncode == 0 else None
    return _help_cache[key]


def snippets(text):
    """(line, command text) for every code block line and inline code span.

    Block lines ending in a backslash are joined; inline spans may wrap lines
    in the source, so newlines inside a span become spaces."""
    out = []
    lines = text.split("\n")
    prose = []  # lines outside fences, blanked inside, so offsets keep their line numbers
    fenced = False
    pending, pending_line = "", 0
    for n, line in enumerate(lines, 1):
        if line.lstrip().startswith("```"):
            fenced = not fenced
            prose.append("")
            continue
        if fenced:
            prose.append("")
            if not pending:
                pending_line = n
            if line.rstrip().endswith("\\"):
                pending += line.rstrip()[:-1] + " "
                continue
            out.append((pending_line, pending + line))
            pending = ""
        else:
            prose.append(line)
    joined = "\n".join(prose)
    for m in re.finditer(r"`([^`]+)`", joined):
        if "\n\n" in m.group(1):
            continue
        out.append((joined.count("\n", 0, m.start()) + 1, m.group(1).replace("\n", " ")))
    return out


def commands(snippet):
    """The token lists of the commands in one snippet: split at pipes, `&&`,
    `;`, `&` and parentheses; comments and leading VAR=value dropped."""
    try:
        lex = shlex.shlex(snippet, posix=True, punctuation_chars="|&;()")
        lex.whitespace_split = True
        lex.commenters = "#"
        tokens = list(lex)
    except ValueError:
        tokens = snippet.split()
    cmds, cur = [], []
    for t in tokens:
        if t and set(t) <= set("|&;()"):
            cmds.append(cur)
            cur = []
        else:
            cur.append(t)
    cmds.append(cur)
    out = []
    for c in cmds:
        while c and re.fullmatch(r"[A-Z_][A-Z0-9_]*=.*", c[0]):
            c = c[1:]
        while c and c[0] in ("nice", "-n", "10", "/usr/bin/time", "time", "exec"):
            c = c[1:]
        if c:
            out.append(c)
    return out


def salam_accepts(words, flag):
    """Whether clap accepts FLAG, hidden ones included: a known flag with
    --help after it prints the help (exit 0), an unknown one is a usage error."""
    key = (tuple(words), flag)
    if key not in _help_cache:
        ok = False
        for form in (flag, flag + "=x"):
            r = subprocess.run([salam_bin(), *words, form, "--help"], capture_output=True, text=True)
            ok = ok or r.returncode == 0
        _help_cache[key] = ok
    return _help_cache[key]


def flags(tokens):
    return [t.split("=", 1)[0] for t in tokens if re.fullmatch(r"--[a-z][a-z0-9-]*(=.*)?", t)]


def has_flag(text, flag):
    return re.search(re.escape(flag) + r"(?![a-z0-9-])", text) is not None


def check_salam(args):
    """Reasons `salam ARGS` is stale, [] if it parses."""
    words = []
    for t in args:
        if t.startswith("-") or not re.fullmatch(r"[a-z][a-z0-9-]*", t):
            break
        words.append(t)
        if words != ["bench"]:
            break
    if not words:
        return []  # `salam --help`, `salam …`: nothing to check
    if salam_help(words) is None:
        return [f"no subcommand `salam {' '.join(words)}`"]
    if words == ["bench"] and len(args) > 1 and not args[1].startswith("-"):
        return [f"no subcommand `salam bench {args[1]}`"]
    text = salam_help(words)
    return [
        f"`salam {' '.join(words)}` has no {f}"
        for f in flags(args[len(words):])
        if f != "--help" and not has_flag(text, f) and not salam_accepts(words, f)
    ]


def packages():
    """Workspace package name → its folder."""
    out = {}
    for manifest in glob.glob(os.path.join(ROOT, "crates/*/Cargo.toml")):
        m = re.search(r'^name\s*=\s*"([^"]+)"', open(manifest).read(), re.M)
        if m:
            out[m.group(1)] = os.path.dirname(manifest)
    return out


def has_target(crate_dir, kind, name):
    folder = {"test": "tests", "bench": "benches", "example": "examples"}[kind]
    if os.path.exists(os.path.join(crate_dir, folder, name + ".rs")) or os.path.isdir(os.path.join(crate_dir, folder, name)):
        return True
    manifest = open(os.path.join(crate_dir, "Cargo.toml")).read()
    return re.search(r'\[\[%s\]\]\s*name\s*=\s*"%s"' % (kind, re.escape(name)), manifest) is not None


def check_cargo(tokens):
    reasons = []
    pkgs = packages()
    rest = tokens[tokens.index("--") + 1:] if "--" in tokens else []
    head = tokens[: tokens.index("--")] if "--" in tokens else tokens
    crate = None
    for i, t in enumerate(head):
        if t == "-p" and i + 1 < len(head):
            crate = head[i + 1]
            if crate not in pkgs:
                reasons.append(f"no workspace package `{crate}`")
                crate = None
        for kind in ("test", "bench", "example"):
            if t == "--" + kind and i + 1 < len(head) and crate:
                if not has_target(pkgs[crate], kind, head[i + 1]):
                    reasons.append(f"package `{crate}` has no {kind} `{head[i + 1]}`")
    if len(head) > 1 and head[1] == "run" and crate == "salam" and rest:
        reasons += check_salam(rest)
    return reasons


def check_script(tokens):
    script = next(t for t in tokens if t.startswith("bench/"))
    path = os.path.join(ROOT, script)
    if not os.path.isfile(path):
        return [f"no script `{script}`"]
    text = open(path).read()
    after = tokens[tokens.index(script) + 1:]
    return [f"`{script}` has no {f}" for f in flags(after) if not has_flag(text, f)]


def check_command(tokens):
    prog = tokens[0]
    if prog in SALAM_NAMES:
        return check_salam(tokens[1:])
    if prog == "cargo":
        return check_cargo(tokens)
    if prog in ("python3", "python", "bash", "sh") and len(tokens) > 1 and tokens[1].startswith("bench/"):
        return check_script(tokens)
    if prog.startswith("bench/") and re.search(r"\.(py|sh)$", prog):
        return check_script(tokens)
    return []


MEASURE = re.compile(r"\d[\d,.]*\s?(?:kbit/s|frames/s|ms\b|µs|%)")
DATE = re.compile(r"20\d\d-\d\d-\d\d")


def undated_sections(text, only=None):
    """Headings of sections that quote measurements and carry no date, nor
    any section above them; with `only`, just the sections under that heading."""
    out, stack = [], []
    text = re.sub(r"(?ms)^```.*?^```", "", text)
    inside = only is None
    for section in re.split(r"(?m)^(?=#{1,6} )", text):
        head = section.split("\n", 1)[0]
        level = len(head) - len(head.lstrip("#")) if head.startswith("#") else 0
        while stack and stack[-1][0] >= level:
            stack.pop()
        dated = bool(DATE.search(section)) or any(d for _, d in stack) or "check_docs: no measurements" in section
        stack.append((level, dated))
        if only is not None and level:
            inside = head.startswith(only) or (inside and level > only.count("#"))
        if inside and MEASURE.search(section) and not dated:
            out.append((head.strip() or "(top)", MEASURE.findall(section)[:3]))
    return out


REPO_PATH = re.compile(r"(?:\.\./shared/|(?:crates|web|proto|tests|bench|fuzz|docker|data|docs)/)[A-Za-z0-9_./-]*")


def stale_paths(path, text):
    """Repository (and ../shared) paths quoted in code, and relative link
    targets, that do not exist. Globs and placeholders are not paths."""
    out = []
    shared = os.path.isdir(os.path.join(ROOT, "../shared"))
    for line, snippet in snippets(text):
        for m in REPO_PATH.finditer(snippet):
            start = m.start()
            if start and (snippet[start - 1].isalnum() or snippet[start - 1] in "/._-"):
                continue  # the tail of a longer path (/tmp/x/docs/…)
            p = m.group(0).rstrip(".,;:")
            if p.startswith("../shared") and not shared:
                continue
            if not os.path.exists(os.path.join(ROOT, p)):
                out.append((line, p))
    for m in re.finditer(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
        target = m.group(1)
        if re.match(r"[a-z]+:", target):
            continue
        if not os.path.exists(os.path.normpath(os.path.join(os.path.dirname(path), target))):
            out.append((text.count("\n", 0, m.start()) + 1, target))
    return out


def check_file(path):
    problems, count = [], 0
    text = open(path, encoding="utf-8").read()
    for line, p in stale_paths(path, text):
        problems.append(f"{os.path.relpath(path, ROOT)}:{line}: `{p}`: no such file or folder")
    for line, snippet in snippets(text):
        for tokens in commands(snippet):
            reasons = check_command(tokens)
            if tokens[0] in SALAM_NAMES + ("cargo", "python3", "bash") or tokens[0].startswith("bench/"):
                count += 1
            for r in reasons:
                problems.append(f"{os.path.relpath(path, ROOT)}:{line}: {' '.join(tokens)}: {r}")
    for head, found in undated_sections(text):
        problems.append(f"{os.path.relpath(path, ROOT)}: section \"{head}\" quotes {', '.join(found)} but carries no date")
    return problems, count


SELF_TEST = """# Example

Measured 2026-12-25: 3 ms with `salam track x --out t.json --live`, in
`crates/fap/src/codec.rs`, not `crates/fap/src/no_such.rs`; see [the map](../docs/no_such.md).

```
salam send clip.salam --server ws://h:1 --room R --no-such-flag
salam no-such-command --out x
cargo test -p salam --test no_such_test
python3 bench/perturb.py /tmp/p --no-such-flag
```

# Undated

It took 4 ms.
"""


def self_test():
    """The checker must catch what it is for: a removed flag, a removed
    subcommand, a missing test target, a script's missing flag and an
    undated measurement; and pass the valid command beside them."""
    import tempfile

    with tempfile.NamedTemporaryFile("w", suffix=".md", dir=os.path.join(ROOT, "bench"), delete=False) as f:
        f.write(SELF_TEST)
    try:
        problems, _ = check_file(f.name)
    finally:
        os.unlink(f.name)
    want = ["`crates/fap/src/no_such.rs`: no such", "`../docs/no_such.md`: no such", "has no --no-such-flag", "no subcommand `salam no-such-command`", "no test `no_such_test`", "`bench/perturb.py` has no --no-such-flag", 'section "# Undated"']
    missed = [w for w in want if not any(w in p for p in problems)]
    extra = [p for p in problems if not any(w in p for w in want)]
    for m in missed:
        print(f"check_docs self-test: not caught: {m}")
    for e in extra:
        print(f"check_docs self-test: wrongly reported: {e}")
    print(f"check_docs self-test: {len(want) - len(missed)} of {len(want)} stale cases caught", file=sys.stderr)
    return 1 if missed or extra else 0


def main(argv):
    if not os.access(salam_bin(), os.X_OK):
        print(f"check_docs: no salam binary at {salam_bin()} (build it, or set SALAM_BIN)", file=sys.stderr)
        return 2
    if argv == ["--self-test"]:
        return self_test()
    files = argv or [os.path.join(ROOT, "README.md"), *sorted(glob.glob(os.path.join(ROOT, "docs/*.md")))]
    problems, count = [], 0
    for f in files:
        p, c = check_file(f)
        problems += p
        count += c
    for p in problems:
        print(p)
    print(f"check_docs: {count} commands in {len(files)} files, {len(problems)} stale", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
