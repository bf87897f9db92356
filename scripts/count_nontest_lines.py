#!/usr/bin/env python3
"""Counts non-blank, non-comment lines of Rust code outside #[cfg(test)] modules under a directory."""
import os
import sys

total = 0
for root, _, files in os.walk(sys.argv[1]):
    for f in files:
        if not f.endswith(".rs"):
            continue
        lines = open(os.path.join(root, f), encoding="utf-8").read().split("\n")
        skip_depth = None
        depth = 0
        pending_test = False
        for line in lines:
            s = line.strip()
            if skip_depth is None and s.startswith("#[cfg(test)]"):
                pending_test = True
                continue
            opens, closes = s.count("{"), s.count("}")
            if pending_test and skip_depth is None:
                if opens:
                    skip_depth = depth
                    pending_test = False
                    depth += opens - closes
                    if depth <= skip_depth:
                        skip_depth = None
                    continue
            if skip_depth is not None:
                depth += opens - closes
                if depth <= skip_depth:
                    skip_depth = None
                continue
            depth += opens - closes
            if s and not s.startswith("//"):
                total += 1
print(total)
