#!/usr/bin/env python3
"""Write an ASCII STL of a flat annular plate (bottom plate with a central orifice).

Defaults: outer radius 0.05 m, hole radius 0.015 m, plane z = 0, 128 segments
around, 8 rings across (rings spaced geometrically so the triangles stay close
to equilateral near the hole instead of long slivers). Normals point +z (into
the particles); LIGGGHTS walls are two-sided, so this is only cosmetic.

    python3 make_plate_stl.py [out.stl] [--outer R] [--inner r] [--segments N]
                              [--rings K] [--z Z]
"""
import argparse
import math


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default="plate_hole.stl")
    ap.add_argument("--outer", type=float, default=0.05)
    ap.add_argument("--inner", type=float, default=0.015)
    ap.add_argument("--segments", type=int, default=128)
    ap.add_argument("--rings", type=int, default=8)
    ap.add_argument("--z", type=float, default=0.0)
    a = ap.parse_args()

    radii = [a.inner * (a.outer / a.inner) ** (k / a.rings) for k in range(a.rings + 1)]
    radii[-1] = a.outer
    n = a.segments

    def pt(r, j):
        t = 2.0 * math.pi * (j % n) / n
        return (r * math.cos(t), r * math.sin(t), a.z)

    tris = []
    for k in range(a.rings):
        r0, r1 = radii[k], radii[k + 1]
        for j in range(n):
            p00, p01 = pt(r0, j), pt(r0, j + 1)
            p10, p11 = pt(r1, j), pt(r1, j + 1)
            # counter-clockwise seen from +z -> normal +z
            tris.append((p00, p10, p11))
            tris.append((p00, p11, p01))

    with open(a.out, "w") as f:
        f.write("solid plate_hole\n")
        for tri in tris:
            f.write("  facet normal 0 0 1\n    outer loop\n")
            for p in tri:
                f.write("      vertex %.9e %.9e %.9e\n" % p)
            f.write("    endloop\n  endfacet\n")
        f.write("endsolid plate_hole\n")
    print("wrote %s: %d triangles, r in [%g, %g], z=%g"
          % (a.out, len(tris), a.inner, a.outer, a.z))


if __name__ == "__main__":
    main()
