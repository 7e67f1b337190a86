"""`handfuse-capture pipelines [NAME|PATH] [--stages]`: the presets, one pipeline checked
and shown, or every stage's settings."""

from __future__ import annotations

HELP = "list the pipeline presets, check a pipeline file, or list every stage's settings"


def add_arguments(parser) -> None:
    # not dest "pipeline": cli reads an unset one as the default preset
    parser.add_argument("name_or_path", nargs="?", type="path", metavar="NAME|PATH",
                        help="a preset or a pipeline YAML file: checked as fuse would read it, "
                             "and shown with the settings each stage changes from its "
                             "defaults")
    parser.add_argument("--stages", action="store_true",
                        help="every stage with each setting's default, bounds and meaning")


def run(args) -> int:
    from handfuse_app.errors import UsageError
    from pipelines.engine import describe_stages

    if args.stages:
        if args.name_or_path is not None:
            raise UsageError(f"--stages lists every stage; give it without {args.name_or_path}")
        print(describe_stages())
        return 0
    if args.name_or_path is None:
        return _list_presets()
    return _show(args.name_or_path)


def _list_presets() -> int:
    from pipelines.engine import PRESETS, load_pipeline

    print("presets (--pipeline NAME; to change one, copy its file and give --pipeline "
          "mine.yaml):")
    for name in PRESETS:
        pipeline = load_pipeline(name)
        print(f"  {name:8} {pipeline.source}  {pipeline.description}")
    print("'pipelines FILE' checks a pipeline file; 'pipelines --stages' lists every "
          "stage's settings")
    return 0


def _show(name_or_path: str) -> int:
    from handfuse_app.inputs import fusion_pipeline, resolved_mode
    from handfuse_app.report import count
    from pipelines.engine import describe_pipeline

    pipeline = fusion_pipeline(name_or_path)  # a bad file is the one error fuse would give
    # a copy of live.yaml renamed runs offline unless --mode live says otherwise
    mode = resolved_mode(pipeline, None)
    print(f"{pipeline.source}: pipeline {pipeline.name}, "
          f"{count(len(pipeline.stages), 'stage')}, runs {mode} unless --mode says otherwise"
          + (f"; {pipeline.description}" if pipeline.description else ""))
    print(describe_pipeline(pipeline))
    return 0
