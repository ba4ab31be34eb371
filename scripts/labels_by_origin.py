#!/usr/bin/env python3
"""Re-key a PACE labels file by the user's own demo names.

`pace data import` renames demos to demo_0, demo_1, ... across all input files and records
where each came from (attributes `origin_file`, `origin_demo` on data/demo_<i>). `pace credit
label` writes its labels under the store's names. This writes the same columns under
/<origin_file>/<origin_demo>/<column>, the layout a VLA training script that reads the
original LIBERO files can join on.

    python3 scripts/labels_by_origin.py annotated.h5 labels.h5 labels_by_origin.h5
"""
import os
import sys

import h5py


def main(store_path, labels_path, out_path):
    tmp_path = out_path + ".tmp.%d" % os.getpid()
    with h5py.File(store_path, "r") as store, h5py.File(labels_path, "r") as labels, h5py.File(tmp_path, "w") as out:
        for key, value in labels["data"].attrs.items():
            out.attrs[key] = value
        for name, group in labels["data"].items():
            attrs = store["data"][name].attrs
            if "origin_file" not in attrs:
                sys.exit("%s: %s has no origin_file (not imported by `pace data import`)" % (store_path, name))
            origin_file = attrs["origin_file"]
            origin_demo = attrs["origin_demo"]
            origin_file = origin_file.decode() if isinstance(origin_file, bytes) else str(origin_file)
            origin_demo = origin_demo.decode() if isinstance(origin_demo, bytes) else str(origin_demo)
            target = out.require_group(origin_file).create_group(origin_demo)
            target.attrs["pace_demo"] = name
            for column, dataset in group.items():
                target.create_dataset(column, data=dataset[()])
    os.replace(tmp_path, out_path)


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    main(*sys.argv[1:])
