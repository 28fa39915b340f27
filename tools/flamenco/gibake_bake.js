// SPDX-License-Identifier: GPL-3.0-or-later
//
// A Flamenco job type that bakes lightmaps with gibake on a Dask cluster: one Flamenco
// task runs `blender -b FILE --command gibake bake --cluster ADDRESS …` on one worker
// machine, which exports the scene and hands the bake's work items to the Dask scheduler;
// the Dask workers (started on the farm's machines, README: Distributed bake) do the
// tracing.  Copy this file into the Manager's `scripts/` folder next to
// flamenco-manager.yaml and restart the Manager (docs/flamenco.md).

const JOB_TYPE = {
    label: "gibake Lightmap Bake",
    settings: [
        { key: "cluster", type: "string", required: true, default: "tcp://scheduler:8786",
          description: "Address of the Dask scheduler the bake's work items run on" },
        { key: "lighting", type: "string", required: true, default: "full",
          choices: ["ao", "direct", "indirect", "full"],
          description: "What the lightmaps hold (gibake's --lighting)" },
        { key: "method", type: "string", required: true, default: "brute",
          choices: ["brute", "path", "ic", "pbgi"],
          description: "Estimator (gibake's --method)" },
        { key: "resolution", type: "int32", default: 512, propargs: {min: 8, max: 16384},
          description: "Texels per side of each lightmap" },
        { key: "samples", type: "int32", default: 128, propargs: {min: 1, max: 1048576},
          description: "Rays per texel (gibake's --samples)" },
        { key: "extra_args", type: "string", default: "", visible: "submission",
          description: "Further gibake bake options, space-separated (for instance '--denoise --bounces 4')" },
        { key: "output_root", type: "string", subtype: "dir_path", required: true, visible: "submission",
          description: "Folder under which the lightmaps and report.json are written (a job-named folder in it)" },
        { key: "save_blend", type: "bool", default: false, visible: "submission",
          description: "Also hook the lightmaps into the materials and save the .blend (gibake's --save)" },

        // Filled in by the add-on that submits the job:
        { key: "blendfile", type: "string", required: true, visible: "web",
          description: "Path of the .blend file to bake" },
    ]
};

function compileJob(job) {
    const settings = job.settings;
    const out = path.join(settings.output_root, job.name);
    const args = [
        "--command", "gibake", "bake",
        "--cluster", settings.cluster,
        "--lighting", settings.lighting,
        "--method", settings.method,
        "--resolution", `${settings.resolution}`,
        "--samples", `${settings.samples}`,
        "--out", out,
    ];
    if (settings.save_blend) {
        args.push("--save");
    }
    for (const word of `${settings.extra_args}`.split(" ")) {
        if (word) {
            args.push(word);
        }
    }
    const task = author.Task("gibake-bake", "blender");
    // `blender-render` runs {blender} {blenderArgs} (-b -y by default) FILE ARGS; `--command`
    // after the file runs gibake's command line on the opened scene.
    task.addCommand(author.Command("blender-render", {
        exe: "{blender}",
        exeArgs: "{blenderArgs}",
        argsBefore: [],
        blendfile: settings.blendfile,
        args: args,
    }));
    job.addTask(task);
}
