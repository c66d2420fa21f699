"""Builds the `skillctl` package: compiles the schema, proto/proto/skillctl.proto, into
`skillctl/skillctl_pb2.py` (and its `.pyi` stub) with grpcio-tools' protoc while building, so
nothing is compiled at import and no system protoc is needed. The rest is in pyproject.toml."""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
SCHEMA = HERE.parent / "proto" / "skillctl.proto"


class BuildWithSchema(build_py):
    def run(self):
        super().run()
        from grpc_tools import protoc

        out = Path(self.build_lib) / "skillctl"
        out.mkdir(parents=True, exist_ok=True)
        if not SCHEMA.is_file():
            raise RuntimeError(f"the schema {SCHEMA} is missing: build from the repository")
        args = [
            "protoc",
            f"-I{SCHEMA.parent}",
            f"--python_out={out}",
            f"--pyi_out={out}",
            str(SCHEMA),
        ]
        if protoc.main(args) != 0:
            raise RuntimeError(f"protoc failed on {SCHEMA}")
        # The schema itself travels with the package, for tools that want the text.
        (out / "skillctl.proto").write_text(SCHEMA.read_text())


setup(cmdclass={"build_py": BuildWithSchema})
