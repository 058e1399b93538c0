"""``fidtrack markers``: a printable sheet that builds a robot: an assembly page, then every face at true scale."""

from __future__ import annotations

from fidtrack.vision.app.commands.common import add_force_argument


def add_arguments(p):
    p.add_argument("--out", required=True, metavar="FILE", help="sheet to write: .pdf (one file) or .svg (one per page)")
    p.add_argument("--structure", default=None, metavar="SPEC", help="structure spec YAML/JSON")
    p.add_argument("--paper", default="a4", choices=["a4", "letter"], help="paper size (default a4)")
    add_force_argument(p, "an existing --out")


def run(args) -> int:
    from fidtrack.markers.sheet import write_sheet
    from fidtrack.vision.app.commands.common import load_structure_arg

    from fidtrack.markers.sheet import CREATOR
    from fidtrack.vision.app.commands.common import check_output_file

    check_output_file(args.out, "--out", "markers", accept=("pdf", "svg"), force=args.force,
                      marker=CREATOR.encode())
    spec = load_structure_arg(args.structure)
    res = write_sheet(spec, args.out, paper=args.paper)
    where = str(res.files[0]) if len(res.files) == 1 else f"{len(res.files)} files: {', '.join(map(str, res.files))}"
    print(f"wrote {res.pages} page(s) ({args.paper}) to {where}: the assembly page, then "
          f"{len(spec.robot_ids)} robots x {spec.faces_per_robot} faces ({spec.family}); print at 100 % and "
          "check the 100 mm bar")
    return 0
