# IKD farm bake: every armature with dynamic bones in BlendFile baked to <action>.KD, one chunk
# of frames per task, then spliced into OutputFile; key for key the one-process ikd.bake of
# Frames (KD is history-free: each frame is its own window simulation).
#
#   openjd run pipeline/openjd/ikd-bake.yaml --step Merge --run-dependencies \
#     -p BlendFile=shot.blend -p OutputFile=out.blend -p Frames=1-240 -p ChunkSize=30 \
#     -p Python=/path/to/python-with-bpy
#
# Chunks and per-task JSON reports go to <OutputFile>.chunks/<Frames>-by-<ChunkSize>/ (shared
# storage on a farm); the merge's report is <OutputFile>.json. Workers run bash (Linux, macOS).
# Exit codes: those of scripts/batch.py (README "Headless batch", docs/limits.md).
specificationVersion: jobtemplate-2023-09
extensions:
  - TASK_CHUNKING
name: "IKD bake, frames {{Param.Frames}}"
parameterDefinitions:
  - name: BlendFile
    type: PATH
    objectType: FILE
    dataFlow: IN
    description: The .blend to bake (opened with its scripts off).
  - name: OutputFile
    type: PATH
    objectType: FILE
    dataFlow: OUT
    description: The .blend saved with the whole <action>.KD of every baked armature.
  - name: Frames
    type: STRING
    default: "1-240"
    description: The frames to bake, first-last.
  - name: ChunkSize
    type: INT
    default: 30
    minValue: 1
    description: Frames baked per task.
  - name: Python
    type: STRING
    default: ""
    description: A Python with the bpy module; empty runs blender -b (blender on the PATH).
  - name: BatchScript
    type: PATH
    objectType: FILE
    dataFlow: IN
    default: ikd_batch.py
    description: The IKD batch command (default this checkout's scripts/batch.py).
steps:
  - name: BakeChunks
    parameterSpace:
      taskParameterDefinitions:
        - name: Frames
          type: CHUNK[INT]
          range: "{{Param.Frames}}"
          chunks:
            defaultTaskCount: "{{Param.ChunkSize}}"
            rangeConstraint: CONTIGUOUS
    script:
      embeddedFiles:
        - name: Run
          type: TEXT
          filename: run.sh
          data: |
            # $1: a Python with bpy ('' for blender -b), $2: the batch script, then its arguments.
            python=$1 script=$2
            shift 2
            if [ -z "$python" ]; then
              exec blender -b -Y --factory-startup --python "$script" -- "$@"
            fi
            exec "$python" "$script" "$@"
      actions:
        onRun:
          command: bash
          args:
            - "{{Task.File.Run}}"
            - "{{Param.Python}}"
            - "{{Param.BatchScript}}"
            - "{{Param.BlendFile}}"
            - --bake
            - --frames
            - "{{Task.Param.Frames}}"
            - --chunk-out
            - "{{Param.OutputFile}}.chunks/{{Param.Frames}}-by-{{Param.ChunkSize}}/{{Task.Param.Frames}}.ikdchunk.json"
            - --report
            - "{{Param.OutputFile}}.chunks/{{Param.Frames}}-by-{{Param.ChunkSize}}/{{Task.Param.Frames}}.json"
  - name: Merge
    dependencies:
      - dependsOn: BakeChunks
    script:
      embeddedFiles:
        - name: Run
          type: TEXT
          filename: run.sh
          data: |
            # $1: a Python with bpy ('' for blender -b), $2: the batch script, then its arguments.
            python=$1 script=$2
            shift 2
            if [ -z "$python" ]; then
              exec blender -b -Y --factory-startup --python "$script" -- "$@"
            fi
            exec "$python" "$script" "$@"
      actions:
        onRun:
          command: bash
          args:
            - "{{Task.File.Run}}"
            - "{{Param.Python}}"
            - "{{Param.BatchScript}}"
            - "{{Param.BlendFile}}"
            - --merge
            - "{{Param.OutputFile}}.chunks/{{Param.Frames}}-by-{{Param.ChunkSize}}"
            - --frames
            - "{{Param.Frames}}"
            - --output
            - "{{Param.OutputFile}}"
            - --report
            - "{{Param.OutputFile}}.json"
