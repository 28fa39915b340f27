"""The Flamenco job type (tools/flamenco/gibake_bake.js) compiled the way Flamenco's
Manager runs it, with stand-ins for its `author` and `path` helpers: one task whose command
line is gibake's own (`blender -b FILE --command gibake bake --cluster …`), and whose
arguments the command-line parser accepts."""

import json
import os
import shutil
import subprocess

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
JOB_TYPE = os.path.join(ROOT, "tools", "flamenco", "gibake_bake.js")

HARNESS = r"""
const fs = require("fs");
const nodePath = require("path");
const source = fs.readFileSync(process.argv[1], "utf8");
const tasks = [];
const author = {
    Task: (name, type) => ({name, type, commands: [], addCommand(c) { this.commands.push(c); }}),
    Command: (type, params) => ({type, params}),
};
const path = {join: (...parts) => nodePath.posix.join(...parts)};
const print = () => {};
const job = {name: "lightmaps", settings: JSON.parse(process.argv[2]), addTask: (t) => tasks.push(t)};
const compileJob = new Function("author", "path", "print", source + "\nreturn [JOB_TYPE, compileJob];")(
    author, path, print);
compileJob[1](job);
console.log(JSON.stringify({settings: compileJob[0].settings.map((s) => s.key), tasks}));
"""


def compile_job(settings):
    if shutil.which("node") is None:
        pytest.skip("node is not installed")
    out = subprocess.run(["node", "-e", HARNESS, JOB_TYPE, json.dumps(settings)], capture_output=True, text=True,
                         timeout=30, check=True)
    return json.loads(out.stdout)


SETTINGS = {"cluster": "tcp://farm:8786", "lighting": "indirect", "method": "pbgi", "resolution": 1024,
            "samples": 64, "extra_args": "--denoise  --bounces 3", "output_root": "/render/bakes",
            "save_blend": True, "blendfile": "/projects/level.blend"}


def test_one_blender_task_running_gibakes_command_line_on_the_cluster():
    compiled = compile_job(SETTINGS)
    assert len(compiled["tasks"]) == 1
    task = compiled["tasks"][0]
    assert task["type"] == "blender" and len(task["commands"]) == 1
    command = task["commands"][0]
    assert command["type"] == "blender-render"
    params = command["params"]
    assert params["blendfile"] == "/projects/level.blend"
    assert params["args"][:3] == ["--command", "gibake", "bake"]
    args = params["args"][3:]
    assert args == ["--cluster", "tcp://farm:8786", "--lighting", "indirect", "--method", "pbgi",
                    "--resolution", "1024", "--samples", "64", "--out", "/render/bakes/lightmaps", "--save",
                    "--denoise", "--bounces", "3"]


def test_its_arguments_are_gibakes_own():
    """What the job passes after `--command gibake bake` parses as gibake's options."""
    from gibake.addon.cli import build_parser

    args = compile_job({**SETTINGS, "save_blend": False, "extra_args": ""})["tasks"][0]["commands"][0]["params"]["args"]
    parsed = build_parser(with_scene=False).parse_args(args[2:])
    assert (parsed.cluster, parsed.lighting, parsed.method, parsed.resolution, parsed.samples) == (
        "tcp://farm:8786", "indirect", "pbgi", 1024, 64)
    assert not parsed.save
