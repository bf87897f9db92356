#!/usr/bin/env python3
"""Regenerates the golden invalid certificates: one defect each, applied to
certificates/mg4/quadratic.cert.json (about problem certificates/mg4/problem.toml), written as
certificates/invalid/<defect>.cert.json with the checker's verdict line in <defect>.expected.
The last two defects set format_version 2 (leaf methods O and TB, a piece's basis). The
central-* defects apply to certificates/mg4/qcl.cert.json, a central certificate (one
Lyapunov function of the whole network) about the same problem. The rounded-* defects apply
to certificates/feeder20/quadratic-linearized.cert.json (about certificates/feeder20/
problem.toml), whose network LMI is proved by the rounded elimination (lmi.frac_bits). The
cnl-* defects apply to certificates/mg3/cnl.cert.json (about certificates/mg3/problem.toml),
a central certificate with a neural V and (Z3') face trees. The linearized-* defects apply to
certificates/mg3/quadratic-linearized.cert.json (about certificates/mg3/problem.toml), whose M
is written sparse (format 3).

Run from the repository root after `cargo build --release -p netlyap-check`; review the
.expected files by hand: each must name the defect. tests/certificates.rs replays them."""
import copy
import json
import subprocess
import sys

BASE = "certificates/mg4/quadratic.cert.json"
PROBLEM = "certificates/mg4/problem.toml"
CHECKER = "./target/release/netlyap-check"

base = json.load(open(BASE))


def first_tree_with_splits(c):
    for n in c["nodes"]:
        for p in n["c2"]:
            if any(t.startswith("S") for t in p["tree"]):
                return p
    raise SystemExit("no split tree")


def leaf_boxes(p):
    """(index, box) of every leaf of a piece's tree, replaying splits with fractions."""
    from fractions import Fraction as F

    def num(s):
        if "/" in s:
            a, b = s.split("/")
            return F(int(a), int(b))
        return F(s)

    out = []
    stack = [[[num(l), num(h)] for l, h in p["box"]]]
    for i, t in enumerate(p["tree"]):
        b = stack.pop()
        if t.startswith("S"):
            _, j, at = t.split(" ")
            j, at = int(j), num(at)
            right = copy.deepcopy(b)
            right[j][0] = at
            b[j][1] = at
            stack.append(right)
            stack.append(b)
        else:
            out.append((i, b))
    return out


def gap(c):
    p = first_tree_with_splits(c)
    # Drop the last leaf: its part of the box is no longer covered.
    p["tree"] = p["tree"][:-1]


def leaf_fails(c):
    # A centered leaf rewritten as natural, where the natural extension is too loose.
    p = first_tree_with_splits(c)
    for i, b in leaf_boxes(p):
        if p["tree"][i] == "C" and all(l > 0 or h < 0 for l, h in b[:1]):
            p["tree"][i] = "N"
            return i
    raise SystemExit("no centered leaf")


def weight(c):
    # P of mg2 scaled by 1.05 (a 5% change of a storage-function weight).
    from fractions import Fraction as F

    s = c["nodes"][1]["storage"]["P"][0][0]
    v = (F(*map(int, s.split("/"))) if "/" in s else F(s)) * F(105, 100)
    c["nodes"][1]["storage"]["P"][0][0] = f"{v.numerator}/{v.denominator}"


def supply(c):
    r = c["nodes"][1]["supply"]
    r[0][0] = "5"


def level(c):
    c["level"] = "1000"


def pivot_order(c):
    o = c["lmi"]["order"]
    o[0], o[1] = o[1], o[0]


def problem_hash(c):
    h = c["problem"]["sha256"]
    c["problem"]["sha256"] = ("0" if h[0] != "0" else "1") + h[1:]


def taylor2_off_origin(c):
    p = first_tree_with_splits(c)
    for i, b in leaf_boxes(p):
        if p["tree"][i] in ("C", "N", "H") and any(l > 0 or h < 0 for l, h in b):
            p["tree"][i] = "T"
            return i
    raise SystemExit("no leaf away from the origin")


def piece_with_origin_leaf(c, dim):
    """The first c2 piece over `dim` variables, and the first of its leaves containing the origin."""
    for n in c["nodes"]:
        for p in n["c2"]:
            if len(p["box"]) == dim:
                for i, b in leaf_boxes(p):
                    if all(l <= 0 <= h for l, h in b):
                        return p, i
    raise SystemExit("no leaf containing the origin")


def outside_inside(c):
    # Format 2: the leaf at the origin of a two-variable piece rewritten as outside (O), but
    # there sum_K V_k = 0 <= c (K = the piece's two nodes).
    c["format_version"] = 2
    p, i = piece_with_origin_leaf(c, 2)
    p["tree"][i] = "O"
    return i


def basis_singular(c):
    # Format 2: the same leaf as taylor2 in a basis (TB), with a singular basis B.
    c["format_version"] = 2
    p, i = piece_with_origin_leaf(c, 2)
    p["tree"][i] = "TB"
    p["basis"] = [["1", "1"], ["1", "1"]]
    return i


def central_level(c):
    # (Z3): the level doubled, beyond the face bound min_j b_j^2/(P^-1)_jj.
    c["level"] = str(2 * float(c["level"]))


def central_outside_inside(c):
    # (Z2): the first leaf whose box contains the origin rewritten as outside (O), but there
    # V(0) = 0 <= c.
    d = c["decrease"]
    for i, b in leaf_boxes(d):
        if all(l <= 0 <= h for l, h in b):
            d["tree"][i] = "O"
            return i
    raise SystemExit("no leaf at the origin")


def cnl_level(c):
    # (Z3'): the level raised to 1.2 c: the face trees prove V > c_old on the faces, and V is
    # below 1.2 c_old somewhere on a face, so a face leaf does not prove.
    from fractions import Fraction as F
    c["level"] = str(F(c["level"]) * F(6, 5))


def cnl_weight(c):
    # A weight of the network part of V halved: V is another function, for which the
    # recorded trees do not prove.
    from fractions import Fraction as F
    w = c["storage"]["W2"]
    w[0][0] = str(F(w[0][0]) / 2)


def rounded_pivot(c):
    # (C5), rounded elimination: pivot 5's numerator raised by one grid step 2^-frac_bits.
    num, den = c["lmi"]["pivots"][5].split("/")
    c["lmi"]["pivots"][5] = f"{int(num) + 1}/{den}"


def rounded_coarse(c):
    # (C5), rounded elimination on the grid 2^-2: each rounding lowers the diagonal by up to
    # one grid step per neighbour, more than the LMI's margin, so a pivot is <= 0. The
    # recorded pivots before it are re-pinned to the recomputed ones (below), so that the
    # non-positive pivot is the only defect.
    c["lmi"]["frac_bits"] = 2


def linearized_m_entry(c):
    # Format 3, sparse M: the first listed entry of M's first row raised by 1/1024, no longer
    # the coupling's Jacobian at the origin (the 1e-9 check).
    from fractions import Fraction as F
    e = c["linearized"]["M"]["rows"][0][0]
    e[1] = str(F(e[1]) + F(1, 1024))


def repin(c, path, problem):
    # Replace each recorded pivot the checker recomputes differently, until it stops on a
    # non-positive pivot instead.
    for _ in range(len(c["lmi"]["pivots"]) + 1):
        with open(path, "w") as out:
            json.dump(c, out, separators=(",", ":"))
        r = subprocess.run([CHECKER, problem, path], capture_output=True, text=True)
        line = (r.stdout.strip().splitlines() or [""])[-1]
        if not line.startswith("INVALID: lmi pivots["):
            return
        k = int(line.split("[")[1].split("]")[0])
        c["lmi"]["pivots"][k] = line.rsplit("recomputed ", 1)[1]
    raise SystemExit("repin: no non-positive pivot")


DEFECTS = {
    "gap-in-cover": gap,
    "leaf-does-not-prove": leaf_fails,
    "changed-weight": weight,
    "changed-supply-entry": supply,
    "raised-level": level,
    "changed-pivot-order": pivot_order,
    "problem-hash-mismatch": problem_hash,
    "taylor2-leaf-without-origin": taylor2_off_origin,
    "outside-leaf-inside": outside_inside,
    "basis-singular": basis_singular,
    "central-level-beyond-face": central_level,
    "central-outside-leaf-inside": central_outside_inside,
    "cnl-level-beyond-faces": cnl_level,
    "cnl-changed-weight": cnl_weight,
    "rounded-pivot-changed": rounded_pivot,
    "rounded-grid-too-coarse": rounded_coarse,
    "linearized-m-entry-changed": linearized_m_entry,
}
central = json.load(open("certificates/mg4/qcl.cert.json"))
rounded = json.load(open("certificates/feeder20/quadratic-linearized.cert.json"))
cnl = json.load(open("certificates/mg3/cnl.cert.json"))
linearized = json.load(open("certificates/mg3/quadratic-linearized.cert.json"))

for name, f in DEFECTS.items():
    if name.startswith("central-"):
        c, problem = copy.deepcopy(central), PROBLEM
    elif name.startswith("cnl-"):
        c, problem = copy.deepcopy(cnl), "certificates/mg3/problem.toml"
    elif name.startswith("linearized-"):
        c, problem = copy.deepcopy(linearized), "certificates/mg3/problem.toml"
    elif name.startswith("rounded-"):
        c, problem = copy.deepcopy(rounded), "certificates/feeder20/problem.toml"
    else:
        c, problem = copy.deepcopy(base), PROBLEM
    f(c)
    path = f"certificates/invalid/{name}.cert.json"
    if f is rounded_coarse:
        repin(c, path, problem)
    with open(path, "w") as out:
        json.dump(c, out, separators=(",", ":"))
        out.write("\n")
    r = subprocess.run([CHECKER, problem, path], capture_output=True, text=True)
    line = (r.stdout.strip().splitlines() or [""])[-1]
    if r.returncode != 1 or not line.startswith("INVALID: "):
        sys.exit(f"{name}: expected INVALID (exit 1), got exit {r.returncode}: {r.stdout}{r.stderr}")
    with open(f"certificates/invalid/{name}.expected", "w") as out:
        out.write(line + "\n")
    print(f"{name}: {line}")
