#!/usr/bin/env python3
"""Layout metrics of the workspace, for architecture reviews: the largest files and functions
(tests excluded), import circles between sibling modules of each crate, and the public items
per crate (items declared `pub` in modules reachable through `pub mod`, plus `pub use` lines).

Reads source text only (comments, strings and `#[cfg(test)]` modules blanked out), so the counts
are approximate: a `crate::a::b` path in code makes an edge from the module it is in to the
sibling module it names; a circle is a strongly connected set of such siblings.

Run: python3 tools/layout_metrics.py [WORKSPACE_ROOT]
"""
import os, re, sys, collections, json

ROOT = sys.argv[1] if len(sys.argv) > 1 else "."
CRATES = {"scensory": "src", "scensory_arm": "arm/src", "scensory_labeling": "labeling/src",
          "scensory_collector": "collector/src", "scensory_dataset": "dataset/src",
          "scensory_train": "train/src", "scensory_sim": "sim/src", "scensory_rig": "rig/src", "scensory_perception": "perception/src"}

def strip(text):
    """Blank out comments, strings and char literals, keeping line structure."""
    out = []; i = 0; n = len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i); j = n if j < 0 else j
            out.append(" " * (j - i)); i = j
        elif text.startswith("/*", i):
            depth = 0; j = i
            while j < n:
                if text.startswith("/*", j): depth += 1; j += 2
                elif text.startswith("*/", j):
                    depth -= 1; j += 2
                    if depth == 0: break
                else: j += 1
            out.append(re.sub(r"[^\n]", " ", text[i:j])); i = j
        elif c == 'r' and re.match(r'r#*"', text[i:i+10]) and (i == 0 or not (text[i-1].isalnum() or text[i-1] == '_')):
            m = re.match(r'r(#*)"', text[i:]); hashes = m.group(1)
            end = text.find('"' + hashes, i + len(m.group(0)))
            end = n if end < 0 else end + 1 + len(hashes)
            out.append(re.sub(r"[^\n]", " ", text[i:end])); i = end
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == '\\' else 1
            out.append(re.sub(r"[^\n]", " ", text[i:j+1])); i = j + 1
        elif c == "'":
            m = re.match(r"'(\\.[^']*|[^\\'])'", text[i:])
            if m:
                out.append(" " * len(m.group(0))); i += len(m.group(0))
            else:
                out.append(c); i += 1
        else:
            out.append(c); i += 1
    return "".join(out)

def files():
    for crate, src in CRATES.items():
        d = os.path.join(ROOT, src)
        if not os.path.isdir(d): continue
        for dp, _, fs in os.walk(d):
            for f in fs:
                if f.endswith(".rs"):
                    p = os.path.join(dp, f)
                    rel = os.path.relpath(p, d)
                    parts = rel[:-3].split(os.sep)
                    if parts[-1] in ("mod", "lib", "main"): parts = parts[:-1]
                    yield crate, p, tuple(parts)

def strip_tests(s):
    """Drop `#[cfg(test)] mod x { ... }` blocks (brace matched)."""
    out = s
    while True:
        m = re.search(r"#\[cfg\(test\)\]\s*(pub(\([^)]*\))?\s+)?mod\s+\w+\s*\{", out)
        if not m: return out
        j = m.end(); depth = 1
        while j < len(out) and depth:
            if out[j] == '{': depth += 1
            elif out[j] == '}': depth -= 1
            j += 1
        out = out[:m.start()] + re.sub(r"[^\n]", " ", out[m.start():j]) + out[j:]

def functions(s):
    res = []
    for m in re.finditer(r"\bfn\s+(\w+)", s):
        j = m.end(); depth = 0
        # find body start: first '{' at paren depth 0, or ';' (declaration)
        par = 0
        while j < len(s):
            ch = s[j]
            if ch in "([<": par += 1
            elif ch in ")]>": par = max(0, par - 1) if ch != '>' or s[j-1] != '-' else par
            if ch == ';' and par == 0: j = -1; break
            if ch == '{' and par == 0: break
            j += 1
        if j < 0 or j >= len(s): continue
        start = s.count("\n", 0, m.start()) + 1
        k = j; depth = 0
        while k < len(s):
            if s[k] == '{': depth += 1
            elif s[k] == '}':
                depth -= 1
                if depth == 0: break
            k += 1
        end = s.count("\n", 0, k) + 1
        res.append((m.group(1), start, end - start + 1))
    return res

def main():
    all_files = list(files())
    sizes = []
    funcs = []
    mods = collections.defaultdict(set)   # crate -> module paths
    text = {}
    for crate, p, mp in all_files:
        raw = open(p).read()
        sizes.append((raw.count("\n"), os.path.relpath(p, ROOT)))
        s = strip_tests(strip(raw))
        text[(crate, mp)] = (p, s)
        mods[crate].add(mp)
        for name, line, n in functions(s):
            funcs.append((n, f"{os.path.relpath(p, ROOT)}:{line} {name}"))
    sizes.sort(reverse=True); funcs.sort(reverse=True)
    print("largest files (lines):")
    for n, p in sizes[:8]: print(f"  {n:5} {p}")
    print("largest functions (lines, tests excluded):")
    for n, p in funcs[:8]: print(f"  {n:5} {p}")
    print("functions over 100 lines:", sum(1 for n, _ in funcs if n > 100))
    # import graph between sibling modules
    cycles_total = 0
    for crate in sorted(mods):
        ms = mods[crate]
        edges = collections.defaultdict(set)
        for mp in ms:
            p, s = text[(crate, mp)]
            refs = set()
            for m in re.finditer(r"\b(crate|super|self)((?:\s*::\s*\w+)+)", s):
                head = m.group(1); tail = [t.strip() for t in m.group(2).split("::") if t.strip()]
                if head == "crate": base = ()
                elif head == "super": base = mp[:-1]
                else: base = mp
                while tail and tail[0] == "super": base = base[:-1]; tail = tail[1:]
                refs.add(tuple(base) + tuple(tail))
            # `use crate::{a, b::c}` groups
            for m in re.finditer(r"\buse\s+(crate|super)\s*::\s*\{([^;]*)\}", s):
                base = () if m.group(1) == "crate" else mp[:-1]
                for item in re.split(r",", m.group(2)):
                    item = item.strip().split("::")[0].strip().strip("{} ")
                    if item: refs.add(tuple(base) + (item,))
            for r in refs:
                # deepest existing module that prefixes r
                tgt = None
                for k in range(len(r), -1, -1):
                    if tuple(r[:k]) in ms: tgt = tuple(r[:k]); break
                if tgt is None or tgt == mp: continue
                # lowest common ancestor and its children
                k = 0
                while k < min(len(mp), len(tgt)) and mp[k] == tgt[k]: k += 1
                if k == len(mp) or k == len(tgt): continue  # ancestor/descendant
                a = mp[:k+1]; b = tgt[:k+1]
                edges[a].add(b)
        # SCCs
        index = {}; low = {}; stack = []; on = set(); sccs = []; counter = [0]
        nodes = set(edges) | {b for v in edges.values() for b in v}
        def strong(v):
            index[v] = low[v] = counter[0]; counter[0] += 1; stack.append(v); on.add(v)
            for w in edges.get(v, ()):
                if w not in index: strong(w); low[v] = min(low[v], low[w])
                elif w in on: low[v] = min(low[v], index[w])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop(); on.discard(w); comp.append(w)
                    if w == v: break
                if len(comp) > 1: sccs.append(comp)
        sys.setrecursionlimit(10000)
        for v in sorted(nodes):
            if v not in index: strong(v)
        for comp in sccs:
            cycles_total += 1
            print(f"circle in {crate}: " + ", ".join("::".join(c) for c in sorted(comp)))
    print("import circles:", cycles_total)
    # public items per crate: pub items (not pub(..)) in modules reachable by pub mod chains
    print("public items per crate:")
    for crate in sorted(mods):
        pubmods = {()}
        changed = True
        while changed:
            changed = False
            for mp in mods[crate]:
                if mp in pubmods or not mp: continue
                parent = mp[:-1]
                if parent in pubmods:
                    p, s = text[(crate, parent)]
                    if re.search(r"(?m)^\s*pub\s+mod\s+" + re.escape(mp[-1]) + r"\s*;", s):
                        pubmods.add(mp); changed = True
        count = 0
        for mp in pubmods:
            p, s = text[(crate, mp)]
            count += len(re.findall(r"(?m)^\s*pub\s+(?:async\s+)?(?:unsafe\s+)?(fn|struct|enum|trait|type|const|static|mod|use)\b", s))
            # inline pub mods
        print(f"  {crate:22} {count:5} in {len(pubmods)} public modules of {len(mods[crate])}")

main()
