#!/usr/bin/env python3
"""Writes the DICOM, slice-folder (PNG, BMP, JPEG), SkyScan and Zarr fixtures of
tests/readers_formats.rs, each by an independent writer: pydicom, Pillow, zarr-python, numpy.

Every volume is the same small scene, a block of one material inside another, with a known
texture, so the Rust tests check every voxel against the formula (not against a copy of the
data) and run `ctmesh extract` on each to a mesh whose box they know:

    block(i, j, k) = inside(i, j, k) · C + (i + 3 j + 7 k) mod 11,
    inside = 3 ≤ i < 9, 3 ≤ j < 7, 3 ≤ k < 7,     dims (x, y, z) = (12, 10, 10),

plus a base value per fixture (below; the Rust tests repeat each formula). Run from the
repository root (pip install numpy pydicom pillow zarr):

    python3 scripts/make-format-fixtures.py

Rerunning gives the same bytes except in the gzip chunks of the v3 arrays, whose gzip headers
carry the time they were written (the values are the same).
"""

import io
import shutil
from pathlib import Path

import numcodecs
import numpy as np
import pydicom
import zarr
from PIL import Image
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.sequence import Sequence
from pydicom.uid import (
    ExplicitVRLittleEndian,
    ImplicitVRLittleEndian,
    JPEG2000Lossless,
    JPEGBaseline8Bit,
    JPEGLSLossless,
    RLELossless,
    generate_uid,
)

ROOT = Path(__file__).resolve().parent.parent / "tests" / "data"
NX, NY, NZ = 12, 10, 10


def block(contrast, nx=NX, ny=NY, nz=NZ):
    """The scene as a (z, y, x) int64 array (x fastest on disk)."""
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    inside = (i >= 3) & (i < 9) & (j >= 3) & (j < 7) & (k >= 3) & (k < 7)
    return (inside * contrast + (i + 3 * j + 7 * k) % 11).astype(np.int64)


def fresh(d: Path):
    if d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True)


# ---------------------------------------------------------------------------------------
# DICOM (pydicom)

CT_IMAGE = "1.2.840.10008.5.1.4.1.1.2"
ENHANCED_CT = "1.2.840.10008.5.1.4.1.1.2.1"
# Fixed UIDs, so rerunning the script gives the same bytes.
SERIES = "1.2.826.0.1.3680043.8.498.1"
STUDY = "1.2.826.0.1.3680043.8.498.2"


def dataset(ts, sop_class, rows, cols, bits=16, signed=False, series=SERIES, n=0):
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = sop_class
    meta.MediaStorageSOPInstanceUID = f"{series}.{n + 100}"
    meta.TransferSyntaxUID = ts
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID = sop_class
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    ds.StudyInstanceUID = STUDY
    ds.SeriesInstanceUID = series
    ds.Modality = "CT"
    ds.PatientName = "Phantom^Block"
    ds.Rows, ds.Columns = rows, cols
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated = bits
    ds.BitsStored = bits
    ds.HighBit = bits - 1
    ds.PixelRepresentation = 1 if signed else 0
    return ds


def slice_file(path, plane, z, ts=ImplicitVRLittleEndian, n=0, **kw):
    """One CT slice at z; `kw` overrides attributes (and `bits_stored`, `iop`)."""
    dtype = plane.dtype
    bits = dtype.itemsize * 8
    ds = dataset(ts, CT_IMAGE, plane.shape[0], plane.shape[1], bits,
                 signed=dtype.kind == "i", series=kw.pop("series", SERIES), n=n)
    ds.BitsStored = kw.pop("bits_stored", bits)
    ds.HighBit = ds.BitsStored - 1
    ds.InstanceNumber = n + 1
    ds.ImagePositionPatient = [kw.pop("x", -12.5), 30.0, z]
    ds.ImageOrientationPatient = kw.pop("iop", [1, 0, 0, 0, 1, 0])
    ds.PixelSpacing = [0.5, 0.25]  # row spacing (y), column spacing (x)
    ds.SliceThickness = 5.0  # not the spacing: the positions are
    for k, v in kw.items():
        setattr(ds, k, v)
    if ts == RLELossless:
        ds.compress(RLELossless, plane, generate_instance_uid=False)
    else:
        ds.PixelData = plane.tobytes()
    ds.save_as(path, enforce_file_format=True)


def dicom():
    d = ROOT / "dicom"
    fresh(d)
    v = block(2000)  # 0 … 2010

    # A CT series: u16 with 12 bits stored, intercept -1024 (so i16 after the rescale),
    # z = 10 + 2.5 k, file names in another order than z (IM7 is k = 0) and the bit 14 set
    # on one slice as an overlay bit would be (masked off by Bits Stored).
    s = d / "ct_series"
    fresh(s)
    order = [7, 3, 9, 0, 5, 1, 8, 2, 6, 4]
    for k in range(NZ):
        stored = (v[k] + 1024).astype(np.uint16)
        if k == 4:
            stored |= 0x4000
        slice_file(s / f"IM{order[k]}.dcm", stored, 10.0 + 2.5 * k, n=k,
                   bits_stored=12, RescaleSlope=1, RescaleIntercept=-1024)

    # An RLE Lossless series of signed samples, slope 0.5 (so f32), positions falling
    # with the instance number (z = 5 - 1.25 n: slice k = NZ-1-n), explicit VR.
    s = d / "rle_series"
    fresh(s)
    for n in range(NZ):
        k = NZ - 1 - n
        stored = (v[k] - 50).astype(np.int16)
        slice_file(s / f"slice{n:03d}.dcm", stored, 5.0 - 1.25 * n, ts=RLELossless, n=n,
                   RescaleSlope=0.5, RescaleIntercept=-100)

    # An enhanced multi-frame file, native: per-frame Plane Position Sequence (frames in
    # falling z), shared orientation, pixel measures and rescale (intercept -1000), and an
    # icon with its own Pixel Data inside a sequence before the image's.
    ds = dataset(ExplicitVRLittleEndian, ENHANCED_CT, NY, NX, 16)
    ds.NumberOfFrames = NZ
    shared = Dataset()
    po = Dataset()
    po.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
    pm = Dataset()
    pm.PixelSpacing = [0.2, 0.1]
    pm.SliceThickness = 9.0
    pv = Dataset()
    pv.RescaleSlope = 1
    pv.RescaleIntercept = -1000
    pv.RescaleType = "HU"
    shared.PlaneOrientationSequence = Sequence([po])
    shared.PixelMeasuresSequence = Sequence([pm])
    shared.PixelValueTransformationSequence = Sequence([pv])
    ds.SharedFunctionalGroupsSequence = Sequence([shared])
    frames = []
    for f in range(NZ):
        g = Dataset()
        pp = Dataset()
        pp.ImagePositionPatient = [1.0, 2.0, 3.0 + 0.3 * (NZ - 1 - f)]
        g.PlanePositionSequence = Sequence([pp])
        frames.append(g)
    ds.PerFrameFunctionalGroupsSequence = Sequence(frames)
    icon = Dataset()
    icon.Rows, icon.Columns = 2, 2
    icon.SamplesPerPixel = 1
    icon.PhotometricInterpretation = "MONOCHROME2"
    icon.BitsAllocated = icon.BitsStored = 8
    icon.HighBit = 7
    icon.PixelRepresentation = 0
    icon.PixelData = bytes([1, 2, 3, 4])
    ds.IconImageSequence = Sequence([icon])
    stack = (v[::-1] + 1000).astype(np.uint16)  # frame f is slice k = NZ-1-f
    ds.PixelData = stack.tobytes()
    ds.save_as(d / "enhanced_multiframe.dcm", enforce_file_format=True)
    # The same with its last frame cut short: shorter than Number of Frames says.
    full = (d / "enhanced_multiframe.dcm").read_bytes()
    (d / "bad_truncated.dcm").write_bytes(full[: len(full) - NX * NY])

    # A multi-frame RLE file of u8 without per-frame positions: Spacing Between Slices.
    ds = dataset(RLELossless, CT_IMAGE, NY, NX, 8)
    ds.NumberOfFrames = NZ
    ds.ImagePositionPatient = [0.0, 0.0, -4.0]
    ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
    ds.PixelSpacing = [0.75, 0.75]
    ds.SpacingBetweenSlices = 1.5
    u8 = block(200).astype(np.uint8)
    ds.compress(RLELossless, u8, generate_instance_uid=False)
    ds.save_as(d / "rle_multiframe.dcm", enforce_file_format=True)

    # A multi-frame JPEG baseline file (8-bit grey, one JPEG per frame written by Pillow and
    # encapsulated by pydicom), lossy: within a few grey levels.
    ds = dataset(JPEGBaseline8Bit, CT_IMAGE, NY, NX, 8)
    ds.NumberOfFrames = NZ
    ds.ImagePositionPatient = [0.0, 0.0, 0.0]
    ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
    ds.PixelSpacing = [1.0, 1.0]
    ds.SpacingBetweenSlices = 1.0
    frames = []
    for k in range(NZ):
        buf = io.BytesIO()
        Image.fromarray((block(200)[k] + 20).astype(np.uint8)).save(
            buf, format="JPEG", quality=100, subsampling=0)
        frames.append(buf.getvalue())
    ds.PixelData = pydicom.encaps.encapsulate(frames)
    ds["PixelData"].VR = "OB"
    ds.save_as(d / "jpeg_multiframe.dcm", enforce_file_format=True)

    # A JPEG 2000 Lossless series of u16 (Pillow's OpenJPEG codestreams, encapsulated by
    # pydicom): exact.
    s = d / "j2k_series"
    fresh(s)
    for k in range(NZ):
        ds = dataset(JPEG2000Lossless, CT_IMAGE, NY, NX, 16, n=k)
        ds.InstanceNumber = k + 1
        ds.ImagePositionPatient = [0.0, 0.0, 2.0 * k]
        ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
        ds.PixelSpacing = [0.5, 0.5]
        buf = io.BytesIO()
        Image.fromarray((v[k] + 1000).astype(np.uint16)).save(buf, format="JPEG2000", no_jp2=True)
        ds.PixelData = pydicom.encaps.encapsulate([buf.getvalue()])
        ds["PixelData"].VR = "OB"
        ds.save_as(s / f"slice{k}.dcm", enforce_file_format=True)

    # Bad series.
    plane = (v[0] + 1024).astype(np.uint16)
    s = d / "bad_missing_slice"
    fresh(s)
    for n, z in enumerate([0.0, 1.0, 2.0, 4.0, 5.0]):  # z = 3 is missing
        slice_file(s / f"IM{n}.dcm", plane, z, n=n)
    s = d / "bad_mixed_sizes"
    fresh(s)
    for n in range(4):
        p = plane[:-1] if n == 2 else plane
        slice_file(s / f"IM{n}.dcm", p, float(n), n=n)
    s = d / "bad_tilted"
    fresh(s)
    c, sn = np.cos(np.radians(10)), np.sin(np.radians(10))
    for n in range(3):
        slice_file(s / f"IM{n}.dcm", plane, float(n), n=n,
                   iop=[round(c, 6), round(sn, 6), 0, round(-sn, 6), round(c, 6), 0])
    s = d / "bad_two_series"
    fresh(s)
    for n in range(3):
        slice_file(s / f"IM{n}.dcm", plane, float(n), n=n,
                   series=SERIES if n != 1 else "1.2.826.0.1.3680043.8.498.9")
    # A transfer syntax ctmesh does not decode (JPEG-LS), with an encapsulated fragment.
    ds = dataset(JPEGLSLossless, CT_IMAGE, NY, NX, 16)
    ds.ImagePositionPatient = [0.0, 0.0, 0.0]
    ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
    ds.PixelSpacing = [1.0, 1.0]
    ds.PixelData = pydicom.encaps.encapsulate([b"\xff\xd8\xff\xf7" + bytes(12)])
    ds["PixelData"].VR = "OB"
    ds.save_as(d / "bad_jpegls.dcm", enforce_file_format=True)


# ---------------------------------------------------------------------------------------
# Slice folders (Pillow) and SkyScan reconstructions (Pillow, the log by hand as NRecon
# writes it)


def slices():
    d = ROOT / "slices"
    fresh(d)
    u8 = block(180) + 20  # 20 … 210
    u16 = block(30000) + 1000  # 1000 … 31010
    for name, arr, ext, mode in [
        ("png8", u8, "png", "L"),
        ("png16", u16, "png", "I;16"),
        ("bmp8", u8, "bmp", "L"),
        ("jpeg8", u8, "jpg", "L"),
    ]:
        s = d / name
        fresh(s)
        for k in range(NZ):
            a = arr[k].astype(np.uint16 if mode == "I;16" else np.uint8)
            img = Image.fromarray(a, mode=None)
            assert img.mode == mode, (name, img.mode)
            # Names in natural order that differ from the lexicographic one.
            kw = {"quality": 100, "subsampling": 0} if ext == "jpg" else {}
            img.save(s / f"img_{k + 1}.{ext}", **kw)
    (d / "png8" / "notes.txt").write_text("not a slice: ignored\n")
    # Bad folders.
    s = d / "bad_sizes"
    fresh(s)
    for k in range(4):
        a = u8[k].astype(np.uint8)
        Image.fromarray(a[:, :-1] if k == 2 else a).save(s / f"s{k}.png")
    s = d / "bad_colour"
    fresh(s)
    for k in range(3):
        rgb = np.stack([u8[k]] * 3, axis=-1).astype(np.uint8)
        if k == 1:
            rgb[4, 5] = [255, 0, 0]
        Image.fromarray(rgb, mode=None).save(s / f"s{k}.bmp")
    s = d / "bad_truncated"
    fresh(s)
    for k in range(3):
        Image.fromarray(u16[k].astype(np.uint16)).save(s / f"s{k}.png")
    b = (s / "s1.png").read_bytes()
    (s / "s1.png").write_bytes(b[: len(b) // 2])

    # SkyScan: NRecon's BMP slices of sections 40 … 49, its preview, its log.
    sky = ROOT / "skyscan"
    fresh(sky)
    s = sky / "bmp"
    fresh(s)
    for k in range(NZ):
        Image.fromarray(u8[k].astype(np.uint8)).save(s / f"sample_rec{40 + k:08d}.bmp")
    Image.fromarray(np.zeros((4, 4), np.uint8)).save(s / "sample_rec_spr.bmp")
    (s / "sample_rec.log").write_text(skyscan_log(
        prefix="sample_rec", first=40, last=49, step=1, digits=8, kind="BMP", pixel=12.5))
    # 16-bit TIFF (Pillow), no Result File Type: the format found.
    s = sky / "tif16"
    fresh(s)
    for k in range(NZ):
        Image.fromarray(u16[k].astype(np.uint16)).save(s / f"scan_rec{k:04d}.tif")
    log = skyscan_log(prefix="scan_rec", first=0, last=NZ - 1, step=1, digits=4, kind="TIF",
                      pixel=7.5)
    (s / "scan_rec.log").write_text(log.replace("Result File Type=TIF\r\n", ""))
    # 16-bit PNG, every second section (z spacing 2 pixels), no index length in the log.
    s = sky / "png16"
    fresh(s)
    for k in range(NZ):
        Image.fromarray(u16[k].astype(np.uint16)).save(s / f"part_rec{100 + 2 * k:04d}.png")
    (s / "part_rec.log").write_text(skyscan_log(
        prefix="part_rec", first=100, last=100 + 2 * (NZ - 1), step=2, digits=None,
        kind="PNG", pixel=4.0))
    # A section missing.
    s = sky / "bad_missing"
    fresh(s)
    for k in range(6):
        if k != 3:
            Image.fromarray(u8[k].astype(np.uint8)).save(s / f"sample_rec{40 + k:08d}.bmp")
    (s / "sample_rec.log").write_text(skyscan_log(
        prefix="sample_rec", first=40, last=45, step=1, digits=8, kind="BMP", pixel=12.5))


def skyscan_log(prefix, first, last, step, digits, kind, pixel):
    """A reconstruction log as NRecon writes one (CRLF, `key=value` in sections)."""
    lines = [
        "[System]",
        "Scanner=Skyscan1272",
        "Instrument S/N=15J05047",
        "Software Version=1.1.19",
        "[Acquisition]",
        "Number of Files=  901",
        "Image Pixel Size (um)=6.000000",
        "Source Voltage (kV)=  60",
        "[Reconstruction]",
        "Reconstruction Program=NRecon",
        "Program Version=Version: 1.7.4.2",
        f"Dataset Prefix={prefix.removesuffix('_rec')}",
        f"First Section={first}",
        f"Last Section={last}",
        f"Section to Section Step={step}",
        f"Sections Count={(last - first) // step + 1}",
        f"Result File Type={kind}",
        "Result File Header Length (bytes)=1134",
        f"Result Image Width (pixels)={NX}",
        f"Result Image Height (pixels)={NY}",
        f"Pixel Size (um)={pixel:.5f}",
        "Minimum for CS to Image Conversion=-0.005000",
        "Maximum for CS to Image Conversion=0.080000",
        f"Filename Prefix={prefix}",
    ]
    if digits is not None:
        lines.append(f"Filename Index Length={digits}")
    return "\r\n".join(lines) + "\r\n"


# ---------------------------------------------------------------------------------------
# Zarr (zarr-python)


def zarrs():
    d = ROOT / "zarr"
    fresh(d)
    v = block(2000) + 1000  # 1000 … 3010
    # v2, u16, zlib, chunks that do not divide the shape.
    a = zarr.create_array(
        d / "v2_u16.zarr", shape=v.shape, chunks=(4, 3, 5), dtype="uint16", zarr_format=2,
        compressors=numcodecs.Zlib(level=6), fill_value=0)
    a[:] = v.astype(np.uint16)
    # v3, f32, gzip, dimension names.
    a = zarr.create_array(
        d / "v3_f32.zarr", shape=v.shape, chunks=(5, 4, 6), dtype="float32", zarr_format=3,
        compressors=zarr.codecs.GzipCodec(level=5), dimension_names=["z", "y", "x"],
        fill_value=0)
    a[:] = (v + 0.25).astype(np.float32)
    # v3, i16, sharded (shards of 2×2×2 chunks), big-endian bytes, zstd; a region at the
    # fill value is not stored, so those chunks come from fill_value.
    w = (-v).astype(np.int16)
    w[:, :, 8:] = -7
    a = zarr.create_array(
        d / "v3_sharded_i16.zarr", shape=v.shape, chunks=(2, 2, 3), shards=(4, 4, 6),
        dtype="int16", zarr_format=3, serializer=zarr.codecs.BytesCodec(endian="big"),
        compressors=zarr.codecs.ZstdCodec(level=3), fill_value=-7)
    a[:] = w
    # OME-Zarr 0.4 (Zarr v2): (c, z, y, x) with c of size 1, two levels, micrometres,
    # the dataset's scale and translation and a multiscale scale after them.
    ome_group(d / "ome_v04.zarr", v.astype(np.uint16), zarr_format=2)
    # OME-Zarr 0.5 (Zarr v3), (z, y, x) in millimetres.
    ome_group(d / "ome_v05.zarr", v.astype(np.uint16), zarr_format=3)

    # Bad arrays: a corrupt chunk, a truncated chunk, axes in another order, int64.
    bad = d / "bad_corrupt_chunk.zarr"
    shutil.copytree(d / "v2_u16.zarr", bad)
    (bad / "1.1.1").write_bytes(b"this is not zlib data at all" * 3)
    bad = d / "bad_truncated_chunk.zarr"
    shutil.copytree(d / "v3_f32.zarr", bad)
    chunk = bad / "c" / "1" / "1" / "1"
    b = chunk.read_bytes()
    chunk.write_bytes(b[: len(b) // 2])
    a = zarr.create_array(
        d / "bad_axes.zarr", shape=v.shape, chunks=v.shape, dtype="uint16", zarr_format=3,
        dimension_names=["x", "y", "z"], fill_value=0)
    a[:] = v.astype(np.uint16)
    a = zarr.create_array(
        d / "bad_int64.zarr", shape=(2, 2, 2), chunks=(2, 2, 2), dtype="int64",
        zarr_format=3, fill_value=0)
    a[:] = 1


def ome_group(path, v, zarr_format):
    g = zarr.open_group(path, mode="w", zarr_format=zarr_format)
    if zarr_format == 2:
        data0, data1 = v[None], v[None, ::2, ::2, ::2]
        axes = [{"name": "c", "type": "channel"}] + [
            {"name": n, "type": "space", "unit": "micrometer"} for n in "zyx"]
        t0 = [{"type": "scale", "scale": [1, 20.0, 5.0, 2.5]},
              {"type": "translation", "translation": [0, 100.0, 50.0, 25.0]}]
        t1 = [{"type": "scale", "scale": [1, 40.0, 10.0, 5.0]},
              {"type": "translation", "translation": [0, 110.0, 52.5, 26.25]}]
        ms = {"version": "0.4", "name": "block", "axes": axes,
              "datasets": [{"path": "0", "coordinateTransformations": t0},
                           {"path": "1", "coordinateTransformations": t1}],
              "coordinateTransformations": [{"type": "scale", "scale": [1, 2.0, 2.0, 2.0]}]}
        g.attrs["multiscales"] = [ms]
        chunks = (1, 4, 5, 6)
    else:
        data0, data1 = v, v[::2, ::2, ::2]
        axes = [{"name": n, "type": "space", "unit": "millimeter"} for n in "zyx"]
        t0 = [{"type": "scale", "scale": [0.3, 0.2, 0.1]},
              {"type": "translation", "translation": [-1.0, 2.0, 3.0]}]
        t1 = [{"type": "scale", "scale": [0.6, 0.4, 0.2]}]
        ms = {"name": "block", "axes": axes,
              "datasets": [{"path": "s0", "coordinateTransformations": t0},
                           {"path": "s1", "coordinateTransformations": t1}]}
        g.attrs["ome"] = {"version": "0.5", "multiscales": [ms]}
        chunks = (4, 5, 6)
    for name, data in [(ms["datasets"][0]["path"], data0), (ms["datasets"][1]["path"], data1)]:
        a = g.create_array(name, shape=data.shape, chunks=chunks[: data.ndim],
                           dtype="uint16", fill_value=0)
        a[:] = data


def main():
    dicom()
    slices()
    zarrs()
    total = sum(f.stat().st_size for n in ["dicom", "slices", "skyscan", "zarr"]
                for f in (ROOT / n).rglob("*") if f.is_file())
    print(f"wrote tests/data/{{dicom,slices,skyscan,zarr}}: {total} bytes")


if __name__ == "__main__":
    main()
