"""Writes the damaged LibTorch archives of tests/tools/bad_input.sh, "Damaged archives": copies of
valid files that qwm wrote, each broken in one way that models/zip_check.h must name, and the fuzz
reproducers of tests/fuzz/corpus/fuzz_checkpoint/crash_* as the files they stand for
(docs/reliability.md, "Checked archives").

usage: zip_fixtures.py CORPUS_DIR RUN_CHECKPOINT WORLD_MODEL WM_CHECKPOINT VWM_CHECKPOINT OUT_DIR

OUT_DIR receives:
  segv.pt, error_escapes.pt  the two run-checkpoint fuzz reproducers (byte 0, the fuzz target's
                             reader, dropped)
  flipped.pt                 RUN_CHECKPOINT with one bit flipped inside its largest entry's data
  entry_4gb.pt               RUN_CHECKPOINT whose directory says its first entry holds 4 GB
  cdir_offset.pt             RUN_CHECKPOINT whose zip64 end record puts the directory past the end
  empty.pt                   an empty file
  wm_flipped.pt, vwm_flipped.pt  WM_CHECKPOINT and VWM_CHECKPOINT (train-wm's and train-vwm's
                             checkpoint.pt), one bit flipped as in flipped.pt
  crafted_payload.pt         WORLD_MODEL's header with the payload of the 4 GB fuzz reproducer
                             (crash_libtorch_zip_size_4gb_allocation), the header's size and
                             checksum made to match it: a crafted file that reaches the payload's zip
"""
import io
import json
import os
import struct
import sys
import zipfile


def write(path, data):
    with open(path, "wb") as f:
        f.write(data)


def reproducer(corpus, name):
    with open(os.path.join(corpus, name), "rb") as f:
        return f.read()[1:]


def data_offset(data, info):
    name_len, extra_len = struct.unpack_from("<HH", data, info.header_offset + 26)
    return info.header_offset + 30 + name_len + extra_len


def central_record(data, name):
    encoded, at = name.encode(), len(data)
    while True:
        at = data.rindex(b"PK\x01\x02", 0, at)
        if data[at + 46:at + 46 + len(encoded)] == encoded and struct.unpack_from("<H", data, at + 28)[0] == len(encoded):
            return at


def entries(data):
    return zipfile.ZipFile(io.BytesIO(data)).infolist()


def flipped(data):
    largest = max(entries(data), key=lambda i: i.file_size)
    out = bytearray(data)
    out[data_offset(data, largest) + largest.file_size // 2] ^= 0x04
    return bytes(out)


def entry_4gb(data):
    out = bytearray(data)
    struct.pack_into("<II", out, central_record(data, entries(data)[0].filename) + 20, 0xFFFFFFF0, 0xFFFFFFF0)
    return bytes(out)


def cdir_offset(data):
    out = bytearray(data)
    struct.pack_into("<Q", out, data.rindex(b"PK\x06\x06") + 48, len(data) + 1000)
    struct.pack_into("<I", out, data.rindex(b"PK\x05\x06") + 16, 0xFFFFFFFF)
    return bytes(out)


def fnv1a64(data):
    h = 1469598103934665603
    for byte in data:
        h = ((h ^ byte) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


def model_parts(data):  # QWMMODEL1\n<N>\n<N bytes of JSON>\n<payload> (models/checkpoint.h)
    first = data.index(b"\n")
    second = data.index(b"\n", first + 1)
    length = int(data[first + 1:second])
    return json.loads(data[second + 1:second + 1 + length]), data[second + 1 + length + 1:]


def crafted_payload(world_model, corpus):
    header, _ = model_parts(world_model)
    _, payload = model_parts(reproducer(corpus, "crash_libtorch_zip_size_4gb_allocation"))
    header["payload_bytes"] = len(payload)
    header["payload_fnv1a64"] = "%016x" % fnv1a64(payload)
    text = json.dumps(header, separators=(",", ":")).encode()
    return b"QWMMODEL1\n" + str(len(text)).encode() + b"\n" + text + b"\n" + payload


if __name__ == "__main__":
    corpus, run_path, world_model_path, wm_path, vwm_path, out = sys.argv[1:7]
    os.makedirs(out, exist_ok=True)
    run = open(run_path, "rb").read()
    write(os.path.join(out, "segv.pt"), reproducer(corpus, "crash_libtorch_script_type_parser_segv"))
    write(os.path.join(out, "error_escapes.pt"), reproducer(corpus, "crash_run_folder_torchscript_error_escapes"))
    write(os.path.join(out, "flipped.pt"), flipped(run))
    write(os.path.join(out, "entry_4gb.pt"), entry_4gb(run))
    write(os.path.join(out, "cdir_offset.pt"), cdir_offset(run))
    write(os.path.join(out, "empty.pt"), b"")
    write(os.path.join(out, "crafted_payload.pt"), crafted_payload(open(world_model_path, "rb").read(), corpus))
    write(os.path.join(out, "wm_flipped.pt"), flipped(open(wm_path, "rb").read()))
    write(os.path.join(out, "vwm_flipped.pt"), flipped(open(vwm_path, "rb").read()))
