#!/usr/bin/env python3
"""Every `qwm ...` command the docs show must still parse: its subcommand exists, each --flag is
one of that subcommand's options, and each key=value override is a config key.

Usage: doc_commands.py QWM SOURCE_DIR [--expect-stale N] (N: the test of the test, on a fixture). Reads README.md, docs/**/*.md (code blocks and inline
`qwm ...` spans) and the `# qwm ...` comments of configs/ and plans/. Words with shell variables,
placeholders (<...>, X, ...) or globs are skipped, not guessed. Prints each stale command with its
file and line; exits 1 if there is one (ctest tools.doc_commands; docs/getting-started.md).
"""
import glob
import os
import re
import shlex
import subprocess
import sys

GLOBAL_WITH_VALUE = {"--threads", "--device"}
GLOBAL_FLAGS = {"--default-malloc", "--version", "-h", "--help"}
# qwm as the command word: at the start of a line or after ;, && or |, past NAME=value words and time.
COMMAND_WORD = re.compile(r"(?:^|(?:&&|;|\|\|?|\()\s*)(?:[A-Z_]+=\S*\s+)*(?:time\s+)?(?:build/tools/)?(qwm (?:--|[a-z]).*)$")
KEY = re.compile(r"^[a-z][a-z0-9_]*(\.[a-z0-9_]+)*$")


def run(qwm, *args):
    return subprocess.run([qwm, *args], capture_output=True, text=True).stdout


def subcommands(qwm, path, cache={}):
    """Names listed under 'Subcommands:' in `qwm <path> --help`."""
    if tuple(path) in cache:
        return cache[tuple(path)]
    text = run(qwm, *path, "--help")
    names, listing = [], False
    for line in text.splitlines():
        if line.startswith("Subcommands:"):
            listing = True
        elif listing and re.match(r"^  [a-z][a-z0-9-]*\s", line):
            names.append(line.split()[0])
        elif listing and line and not line.startswith(" "):
            listing = False
    cache[tuple(path)] = names
    return names


def command_tree(qwm):
    tree = {}
    def walk(path):
        for name in subcommands(qwm, path):
            tree[tuple(path + [name])] = None
            walk(path + [name])
    walk([])
    return tree


def options_of(qwm, path, cache={}):
    if path not in cache:
        cache[path] = set(re.findall(r"(?<![\w-])(--?[a-zA-Z][\w-]*)", run(qwm, *path, "--help")))
    return cache[path]


def commands_in(path):
    """(line number, command text) of each qwm command in a markdown or YAML file."""
    found = []
    lines = open(path, encoding="utf-8").read().splitlines()
    in_code = False
    pending, start = "", 0
    for number, line in enumerate(lines, 1):
        if path.endswith(".md") and line.strip().startswith("```"):
            in_code = not in_code
            continue
        if path.endswith(".yaml"):
            match = re.match(r"^#\s*(qwm .*)$", line)
            if match:
                found.append((number, match.group(1)))
            continue
        if in_code:
            text = pending + " " + line.strip() if pending else line.strip()
            if pending == "":
                start = number
            if text.endswith("\\"):
                pending = text[:-1]
                continue
            pending = ""
            match = COMMAND_WORD.search(text)
            if match and not text.startswith("#"):
                found.append((start, match.group(1)))
        else:
            for span in re.findall(r"`((?:build/tools/)?qwm [^`]+)`", line):
                found.append((number, span.replace("build/tools/", "")))
    return found


def words_of(text):
    text = re.split(r"\s#\s|\s+#\s*$", text)[0]  # a trailing shell comment
    text = re.split(r"[;|&]|\$\(", text)[0]
    try:
        return shlex.split(text)
    except ValueError:
        return None


def placeholder(word):
    return any(mark in word for mark in ("$", "<", ">", "...", "*", "[", "]", "{", "}")) or word in ("X", "N", "F", "K", "DIR")


def check(qwm, tree, keys, text):
    """The problem with one documented command, or None."""
    words = words_of(text)
    if not words or words[0] != "qwm":
        return None
    i = 1
    while i < len(words) and words[i].startswith("-"):
        if words[i] in GLOBAL_WITH_VALUE:
            i += 2
        elif words[i] in GLOBAL_FLAGS or words[i].startswith("--threads=") or words[i].startswith("--device="):
            i += 1
        else:
            return f"unknown global option {words[i]}"
    path = []
    while i < len(words) and tuple(path + [words[i]]) in tree:
        path.append(words[i])
        i += 1
    if not path:
        if i >= len(words) or placeholder(words[i]) or words[i] in ("...",):
            return None
        return f"no subcommand '{words[i]}'"
    if subcommands(qwm, path) and i == len(words):
        return None  # a group named on its own
    options = options_of(qwm, tuple(path))
    after_dashes = False
    for word in words[i:]:
        if word == "--":
            after_dashes = True  # qwm launch -- <command>: checked as its own command below
            break
        if placeholder(word.split("=")[0]):
            continue
        if word.startswith("-"):
            flag = word.split("=")[0]
            if flag not in options:
                return f"'{' '.join(path)}' has no option {flag}"
        elif "=" in word and KEY.match(word.split("=")[0]) and word.split("=")[0] not in keys:
            return f"no config key '{word.split('=')[0]}'"
    if after_dashes:
        rest = words[words.index("--") + 1:]
        return check(qwm, tree, keys, "qwm " + shlex.join(rest)) if rest else None
    return None


def main():
    qwm, root = sys.argv[1], sys.argv[2]
    expected = int(sys.argv[4]) if len(sys.argv) > 4 and sys.argv[3] == "--expect-stale" else 0
    tree = command_tree(qwm)
    keys = {line.split()[0] for line in run(qwm, "config", "keys").splitlines() if line.strip()}
    sources = [os.path.join(root, "README.md")] + sorted(glob.glob(os.path.join(root, "docs", "**", "*.md"), recursive=True))
    sources += sorted(glob.glob(os.path.join(root, "configs", "**", "*.yaml"), recursive=True))
    sources += sorted(glob.glob(os.path.join(root, "plans", "*.yaml")))
    checked, stale = 0, []
    for source in sources:
        for number, text in commands_in(source):
            checked += 1
            problem = check(qwm, tree, keys, text)
            if problem:
                stale.append(f"{os.path.relpath(source, root)}:{number}: {problem}: {text}")
    for line in stale:
        print("STALE:", line)
    print(f"{checked} documented qwm commands checked, {len(stale)} stale")
    return 0 if len(stale) == expected else 1


if __name__ == "__main__":
    sys.exit(main())
