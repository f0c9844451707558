"""``runbot im``: internal-model weights to and from FANN 2.x ``.net`` files."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from runbot_hw.cli.common import add_out, check_output
from runbot_hw.errors import ConfigError


def register(sub: Any) -> None:
    im = sub.add_parser(
        "im", help="convert internal-model weights to and from FANN .net files",
        description="export F.yaml -o OUT.net: write the weights as a FANN_FLO_2.1 network. "
        "import IN.net -o F.yaml: read a FANN 2.x 12-h-1 network (tanh hidden, linear output; "
        "inputs taken in calibration/im order).")
    im.add_argument("action", choices=("export", "import"), help="which way to convert")
    im.add_argument("source", type=Path, help="the YAML weights (export; or a shipped IM by its "
                    "bare name, e.g. paper-table2) or .net file (import)")
    add_out(im, "the file to write: OUT.net (export) or F.yaml (import)", required=True)
    im.add_argument("--name", help="import: model name (default: the file's stem)")
    im.set_defaults(func=im_command)


def im_command(args: argparse.Namespace) -> int:
    from runbot_hw.config.run_config import load_im
    from runbot_hw.config.shipped_files import resolve_file
    from runbot_hw.offline.fann_files import load_fann, to_fann
    from runbot_hw.output_files import replacing
    from runbot_hw.yaml_files import write_yaml

    if args.action == "export":
        args.source = resolve_file("im", args.source)
    check_output(args.out, f"im {args.action}", args.source)
    if args.action == "export":
        text = to_fann(load_im(args.source))
        try:
            with replacing(args.out) as partial:  # a link at the name is replaced, not followed
                partial.write_text(text, encoding="ascii")
        except OSError as exc:
            raise ConfigError(f"{args.out}: cannot write: {exc.strerror}") from None
        print(f"FANN network: {args.out}")
        return 0
    weights = load_fann(args.source, args.name)
    write_yaml(args.out, {**weights.as_dict(), "source": str(args.source)},
               f"imported from {args.source} by runbot im import")
    print(f"weights: {args.out}")
    return 0
