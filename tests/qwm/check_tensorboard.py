#!/usr/bin/env python3
"""Reads a run's TensorBoard event files (RUN_DIR/tb/) back with python3-protobuf and checks them
against its metrics.csv (tests/qwm/test_tensorboard.cpp; docs/training.md "TensorBoard").

Usage: check_tensorboard.py RUN_DIR [--images N] [--files N]

The Event and Summary messages are built here at run time from TensorBoard's field numbers
(tensorboard/compat/proto/event.proto and summary.proto), so no generated code is needed. Checked:
each record's two masked CRC-32Cs (computed here, apart from the C++ code), the file name, each file
starting with file_version "brain.Event:2", no (tag, step) twice over all files, the scalars being
exactly metrics.csv's rows as float32, and each image holding a PNG of its stated size.
Prints "tensorboard ok: ..." and exits 0, or names the first difference and exits 1.
"""
import argparse
import csv
import math
import os
import re
import struct
import sys

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

F = descriptor_pb2.FieldDescriptorProto


def crc32c_table():
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0x82F63B78 if crc & 1 else 0)
        table.append(crc)
    return table


TABLE = crc32c_table()


def masked_crc32c(data):
    crc = 0xFFFFFFFF
    for b in data:
        crc = TABLE[(crc ^ b) & 0xFF] ^ (crc >> 8)
    crc ^= 0xFFFFFFFF
    return ((((crc >> 15) | (crc << 17)) & 0xFFFFFFFF) + 0xA282EAD8) & 0xFFFFFFFF


def add_field(message, name, number, kind, type_name=None, oneof=None):
    field = message.field.add(name=name, number=number, type=kind, label=F.LABEL_OPTIONAL)
    if type_name:
        field.type_name = type_name
    if oneof is not None:
        field.oneof_index = oneof


def event_class():
    """tensorflow.Event with the fields a qwm run writes."""
    proto = descriptor_pb2.FileDescriptorProto(name="qwm_check/event.proto", package="tensorflow", syntax="proto3")
    summary = proto.message_type.add(name="Summary")
    image = summary.nested_type.add(name="Image")
    add_field(image, "height", 1, F.TYPE_INT32)
    add_field(image, "width", 2, F.TYPE_INT32)
    add_field(image, "colorspace", 3, F.TYPE_INT32)
    add_field(image, "encoded_image_string", 4, F.TYPE_BYTES)
    value = summary.nested_type.add(name="Value")
    value.oneof_decl.add(name="value")
    add_field(value, "tag", 1, F.TYPE_STRING)
    add_field(value, "simple_value", 2, F.TYPE_FLOAT, oneof=0)
    add_field(value, "image", 4, F.TYPE_MESSAGE, ".tensorflow.Summary.Image", oneof=0)
    summary.field.add(name="value", number=1, type=F.TYPE_MESSAGE, label=F.LABEL_REPEATED,
                      type_name=".tensorflow.Summary.Value")
    event = proto.message_type.add(name="Event")
    event.oneof_decl.add(name="what")
    add_field(event, "wall_time", 1, F.TYPE_DOUBLE)
    add_field(event, "step", 2, F.TYPE_INT64)
    add_field(event, "file_version", 3, F.TYPE_STRING, oneof=0)
    add_field(event, "summary", 5, F.TYPE_MESSAGE, ".tensorflow.Summary", oneof=0)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(proto)
    descriptor = pool.FindMessageTypeByName("tensorflow.Event")
    if hasattr(message_factory, "GetMessageClass"):
        return message_factory.GetMessageClass(descriptor)
    return message_factory.MessageFactory(pool).GetPrototype(descriptor)


def records(path):
    """The data of each TFRecord of a file, its CRCs checked; the file must end on a record."""
    data = open(path, "rb").read()
    at = 0
    while at < len(data):
        header = data[at:at + 8]
        if len(data) - at < 12:
            fail(f"{path}: {len(data) - at} bytes after the last record")
        (length,) = struct.unpack("<Q", header)
        (length_crc,) = struct.unpack("<I", data[at + 8:at + 12])
        if length_crc != masked_crc32c(header):
            fail(f"{path}: record at byte {at}: the length's CRC does not match")
        body = data[at + 12:at + 12 + length]
        if len(body) != length or len(data) < at + 16 + length:
            fail(f"{path}: record at byte {at} is cut short")
        (body_crc,) = struct.unpack("<I", data[at + 12 + length:at + 16 + length])
        if body_crc != masked_crc32c(body):
            fail(f"{path}: record at byte {at}: the data's CRC does not match")
        yield body
        at += 16 + length


def png_size(png):
    if png[:8] != b"\x89PNG\r\n\x1a\n" or png[12:16] != b"IHDR":
        fail("an image is not a PNG")
    width, height = struct.unpack(">II", png[16:24])
    return height, width


def float32(text):
    value = float(text)
    if math.isnan(value):
        return value
    try:
        return struct.unpack("<f", struct.pack("<f", value))[0]
    except OverflowError:
        return math.copysign(math.inf, value)


def same(a, b):
    return (math.isnan(a) and math.isnan(b)) or a == b


def fail(message):
    print(f"check_tensorboard: {message}")
    sys.exit(1)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("run_dir")
    parser.add_argument("--images", type=int, default=0, help="image events expected")
    parser.add_argument("--files", type=int, default=0, help="event files expected (0: any number)")
    args = parser.parse_args()
    Event = event_class()
    tb = os.path.join(args.run_dir, "tb")
    names = sorted(n for n in os.listdir(tb) if "tfevents" in n)
    if not names or (args.files and len(names) != args.files):
        fail(f"{tb} holds {len(names)} event files, expected {args.files or 'some'}")
    host = re.escape(os.uname().nodename)
    scalars, images = {}, 0
    for name in names:
        if not re.fullmatch(rf"events\.out\.tfevents\.\d{{10}}\.{host}(\.\d+)?", name):
            fail(f"event file name {name}")
        for index, body in enumerate(records(os.path.join(tb, name))):
            event = Event()
            event.ParseFromString(body)
            if event.wall_time < 1e9:
                fail(f"{name}: wall_time {event.wall_time}")
            if index == 0:
                if event.file_version != "brain.Event:2" or event.step != 0:
                    fail(f"{name} does not start with file_version brain.Event:2")
                continue
            if len(event.summary.value) != 1:
                fail(f"{name}: an event with {len(event.summary.value)} values")
            value = event.summary.value[0]
            if value.WhichOneof("value") == "image":
                if png_size(value.image.encoded_image_string) != (value.image.height, value.image.width):
                    fail(f"{name}: image {value.tag} at {event.step}: the PNG's size is not the stated one")
                if value.image.colorspace != 3:
                    fail(f"{name}: image colorspace {value.image.colorspace}")
                images += 1
                continue
            key = (value.tag, event.step)
            if key in scalars:
                fail(f"{value.tag} at step {event.step} is written twice")
            scalars[key] = value.simple_value
    rows = {}
    with open(os.path.join(args.run_dir, "metrics.csv")) as f:
        for row in csv.DictReader(f):
            rows[(row["metric"], int(row["env_steps"]))] = float32(row["value"])
    if set(rows) != set(scalars):
        only_csv, only_tb = sorted(set(rows) - set(scalars)), sorted(set(scalars) - set(rows))
        fail(f"metrics.csv and tb/ differ: only in metrics.csv {only_csv[:5]}, only in tb/ {only_tb[:5]}")
    for key, value in rows.items():
        if not same(value, scalars[key]):
            fail(f"{key}: metrics.csv has {value}, tb/ {scalars[key]}")
    if images != args.images:
        fail(f"{images} image events, expected {args.images}")
    print(f"tensorboard ok: {len(names)} files, {len(scalars)} scalars, {images} images")


if __name__ == "__main__":
    main()
