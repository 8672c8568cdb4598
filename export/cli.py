"""The export command of `freemotion`: a trained run to the onnxruntime model bundle (torch, imported
only when it runs)."""
from __future__ import annotations

from export.bundle import ServedSampler
from model.diffusion import SOLVERS


# ---------------------------------------------------------------- export
def _add_export(subparsers) -> None:
    p = subparsers.add_parser("export", help="export a trained run to the onnxruntime model bundle",
                              description="Export the denoisers of --run (stage1.pt; spatial.pt, else stage2.pt) and "
                                          "the MiniLM text encoder to ONNX, checked against torch, with tokenizer.json "
                                          "and manifest.json (config, skeleton, statistics, eval figures, sha256 of "
                                          "every file).")
    p.add_argument("--run", dest="run_dir", metavar="DIR", required=True,
                   help="run directory: stage1.pt, stage2.pt and (optional) spatial.pt")
    p.add_argument("--out", required=True, help="bundle directory (created if missing; its bundle files are replaced)")
    p.add_argument("--int8-text", choices=("auto", "on", "off"), default="auto",
                   help="int8 text encoder weights: auto keeps them if their cosine to torch is >= 0.999, else "
                        "float32 (default); on fails instead; off exports float32")
    served = ServedSampler()
    p.add_argument("--steps", type=int, default=served.steps,
                   help=f"the service's default sampler steps (default {served.steps})")
    p.add_argument("--solver", choices=tuple(SOLVERS), default=served.solver,
                   help=f"the service's sampler (default {served.solver})")
    p.add_argument("--guidance", type=float, default=served.guidance_scale,
                   help=f"the service's classifier-free guidance scale (default {served.guidance_scale:g})")
    p.set_defaults(run=_run_export)


def _run_export(args) -> int:
    from export.onnx_export import ExportError, export_bundle

    try:
        export_bundle(args.run_dir, args.out, int8_text=args.int8_text,
                      sampler=ServedSampler(steps=args.steps, solver=args.solver, guidance_scale=args.guidance))
    except (ExportError, FileNotFoundError, ValueError) as error:
        raise SystemExit(f"freemotion export: {error}") from None
    return 0


COMMANDS = (_add_export,)
