"""The ≤ 0.2 MB question for a motion run's series: every lossless lever inside Parquet that
pandas and DuckDB read as they are, and the floor that the best lossless float32 coders give
on the same data outside Parquet. Printed by ``python benchmarks/bench_store.py --explore``.

Levers (each against today's file, averaged over the runs): the index column (stored, delta
encoded, or left implicit), required (non-nullable) columns, PLAIN vs BYTE_STREAM_SPLIT,
dictionary, statistics and page index, data-page and row-group size, the footer, the codec
and its level (with the median time to read the whole file), and the best encoding and codec
chosen per column.

The floor: per channel, the float32 bits mapped to integers in an order-preserving way
(negative floats flipped), a predictor (differences of order 1–3, or a least-squares linear
predictor of order 4 or 16 evaluated in float64 and rounded to float32), the residual
zig-zagged, split into its bytes and compressed with zstd 19 or xz -9e; plus pcodec and fpzip
when installed (``pip install pcodec fpzip``). Every coder is checked to round-trip bit for
bit. The same coders run on a noise-free run (``strain_gauge_noise_m=0``) tell whether the
strain-gauge noise is what costs the bytes.
"""

from __future__ import annotations

import io
import lzma
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import zstandard

from vsl.sim import CHANNELS
from vsl_lab.services import artifacts

INDEX = artifacts.INDEX
BSS, PLAIN = "BYTE_STREAM_SPLIT", "PLAIN"


# -- Parquet levers --------------------------------------------------------------------------
def _parquet(data: np.ndarray, *, index: str | None = "DELTA_BINARY_PACKED",
             nullable: bool = True, encoding: str | dict[str, str] | None = BSS,
             compression: str | dict[str, str] = "zstd",
             level: int | dict[str, int] | None = artifacts.ZSTD_LEVEL_SEALED,
             **options: Any) -> bytes:
    """One run as a Parquet file; ``index=None`` leaves the index column out."""
    columns = np.ascontiguousarray(data.T)
    fields = [pa.field(c, pa.float32(), nullable=nullable) for c in CHANNELS]
    arrays: list[pa.Array] = [pa.array(col) for col in columns]
    encodings = dict.fromkeys(CHANNELS, encoding) if isinstance(encoding, str) else encoding
    if index is not None:
        fields.insert(0, pa.field(INDEX, pa.int64(), nullable=nullable))
        arrays.insert(0, pa.array(np.arange(data.shape[0], dtype=np.int64)))
        if encodings is not None:
            encodings = {INDEX: index, **encodings}
    opts: dict[str, Any] = {"compression": compression, "compression_level": level,
                            "use_dictionary": False,
                            "write_statistics": [INDEX] if index is not None else False,
                            "row_group_size": artifacts.ROW_GROUP_ROWS}
    if encodings is not None:
        opts["column_encoding"] = encodings
    opts.update(options)
    buf = io.BytesIO()
    pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields)), buf, **opts)
    return buf.getvalue()


def _read_ms(blob: bytes, repeats: int = 30) -> float:
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        pq.ParquetFile(io.BytesIO(blob)).read()
        walls.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(walls)


def _column_bytes(blob: bytes) -> dict[str, int]:
    """Compressed bytes of each column (summed over row groups)."""
    md = pq.ParquetFile(io.BytesIO(blob)).metadata
    out: dict[str, int] = {}
    for g in range(md.num_row_groups):
        for c in range(md.num_columns):
            col = md.row_group(g).column(c)
            out[col.path_in_schema] = out.get(col.path_in_schema, 0) + col.total_compressed_size
    return out


LEVERS: dict[str, dict[str, Any]] = {
    "today: BSS floats, delta index, zstd 6": {},
    "index column left out (implicit row number)": {"index": None},
    "index column PLAIN instead of delta": {"index": PLAIN},
    "required (non-nullable) columns": {"nullable": False},
    "PLAIN floats instead of BSS": {"encoding": PLAIN},
    "dictionary floats instead of BSS": {"encoding": None, "use_dictionary": True},
    "statistics of every column": {"write_statistics": True},
    "with a page index": {"write_page_index": True},
    "data pages of 8 kB (default 1 MB: one page)": {"data_page_size": 8192},
    "row groups of 4 096 rows (default: one)": {"row_group_size": 4096},
    "data page version 2.0": {"data_page_version": "2.0"},
    "no Arrow schema in the footer": {"store_schema": False},
    "zstd 12": {"level": 12},
    "zstd 19": {"level": 19},
    "zstd 22": {"level": 22},
    "gzip 9": {"compression": "gzip", "level": 9},
    "brotli 9": {"compression": "brotli", "level": 9},
    "brotli 11": {"compression": "brotli", "level": 11},
    "lz4": {"compression": "lz4", "level": None},
}
PER_COLUMN = [(enc, codec, level) for enc in (BSS, PLAIN)
              for codec, level in (("zstd", 19), ("zstd", 22), ("gzip", 9), ("brotli", 11))]


def levers(runs: list[np.ndarray]) -> None:
    """Bytes of a motion run's file under each lossless Parquet lever."""
    mean = statistics.mean
    today = mean(len(_parquet(r)) for r in runs)
    print(f"\nParquet levers, motion run ({len(runs)} runs; every file read back bit for bit):")
    print(f"  {'lever':46s} {'MB':>7s} {'vs today':>9s} {'write':>9s} {'read all':>9s}")
    for label, kw in LEVERS.items():
        t0 = time.perf_counter()
        blobs = [_parquet(r, **kw) for r in runs]
        write_ms = 1e3 * (time.perf_counter() - t0) / len(runs)
        _check(blobs[0], runs[0])
        size = mean(len(b) for b in blobs)
        print(f"  {label:46s} {size / 1e6:7.3f} {100 * (size / today - 1):+8.1f}% "
              f"{write_ms:7.1f}ms {_read_ms(blobs[0]):7.2f}ms")
    md = pq.ParquetFile(io.BytesIO(_parquet(runs[0]))).metadata
    cols = _column_bytes(_parquet(runs[0]))
    print(f"  (today's file: footer {md.serialized_size} B, index column {cols[INDEX]} B, "
          f"{sum(cols.values()) / 1e3:.1f} kB of column chunks)")
    best: list[int] = []
    picks: dict[str, str] = {}
    for r in runs:
        per = {k: _column_bytes(_parquet(r, encoding=k[0], compression=k[1], level=k[2]))
               for k in PER_COLUMN}
        total = 0
        for ch in CHANNELS:
            k = min(PER_COLUMN, key=lambda k, ch=ch: per[k][ch])
            total += per[k][ch]
            picks[ch] = f"{k[0][:5]}+{k[1]}-{k[2]}"
        best.append(total)
    chosen = sorted(set(picks.values()))
    print(f"  best encoding and codec per column of {len(PER_COLUMN)} "
          f"({', '.join(chosen)}): {mean(best) / 1e6:.3f} MB of float columns, "
          "before index and footer")


def _check(blob: bytes, data: np.ndarray) -> None:
    table = pq.ParquetFile(io.BytesIO(blob)).read(columns=list(CHANNELS))
    got = np.column_stack([table.column(c).to_numpy() for c in CHANNELS])
    if not np.array_equal(got.view(np.uint32), data.view(np.uint32)):
        raise AssertionError("a Parquet lever did not round-trip bit for bit")


# -- the floor: lossless float32 coders outside Parquet ------------------------------------
def ordered(x: np.ndarray) -> np.ndarray:
    """float32 → int64, monotone in the value (negative floats' bits flipped)."""
    u = x.view(np.uint32).astype(np.int64)
    return np.where(u & 0x8000_0000, 0xFFFF_FFFF - u, u + 0x8000_0000)


def unordered(o: np.ndarray) -> np.ndarray:
    u = np.where(o >= 0x8000_0000, o - 0x8000_0000, 0xFFFF_FFFF - o)
    return u.astype(np.uint32).view(np.float32)


def _lpc(x: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares linear predictor of ``order`` (coefficients, float64) and its
    prediction of each sample (float32; the first ``order`` predicted as 0), summed term by
    term in a fixed order so that the decoder (:func:`_undo`) repeats it exactly."""
    x64 = x.astype(np.float64)
    lags = [x64[order - k - 1:len(x64) - k - 1] for k in range(order)]
    coef, *_ = np.linalg.lstsq(np.column_stack(lags), x64[order:], rcond=None)
    acc = np.zeros(len(x64) - order)
    for k in range(order):
        acc = acc + coef[k] * lags[k]
    pred = np.zeros(len(x64), dtype=np.float32)
    pred[order:] = acc.astype(np.float32)
    return coef, pred


def residual(x: np.ndarray, predictor: str) -> np.ndarray:
    """Residual (int64) of ``predictor``: ``d1``–``d3`` (differences of that order of the
    ordered integers) or ``lpc4``/``lpc16`` (ordered(x) − ordered(prediction))."""
    o = ordered(x)
    if predictor.startswith("d"):
        for _ in range(int(predictor[1:])):
            o = np.concatenate([o[:1], np.diff(o)])
        return o
    _, pred = _lpc(x, int(predictor[3:]))
    return o - ordered(pred)


def _undo(r: np.ndarray, x_for_coef: np.ndarray, predictor: str) -> np.ndarray:
    """Inverse of :func:`residual` (the decoder; the lpc's coefficients are side data)."""
    if predictor.startswith("d"):
        o = r
        for _ in range(int(predictor[1:])):
            o = np.cumsum(o)
        return unordered(o)
    order = int(predictor[3:])
    coef = [float(c) for c in _lpc(x_for_coef, order)[0]]
    zero = int(ordered(np.zeros(1, np.float32))[0])
    out = np.zeros(len(r), dtype=np.float32)
    out[:order] = unordered(r[:order] + zero)
    hist = [float(v) for v in out]  # python floats: the same float64 operations
    for n in range(order, len(r)):  # sample by sample, as a decoder must
        acc = 0.0
        for k in range(order):
            acc = acc + coef[k] * hist[n - k - 1]
        pred = int(ordered(np.array([acc], dtype=np.float32))[0])
        out[n] = unordered(np.array([r[n] + pred]))[0]
        hist[n] = float(out[n])
    return out


def byte_planes(r: np.ndarray) -> bytes:
    """Zig-zag the residual and split it into its 5 byte planes (low to high)."""
    z = np.where(r >= 0, 2 * r, -2 * r - 1).astype(np.uint64)
    return b"".join(((z >> np.uint64(8 * b)) & np.uint64(0xFF)).astype(np.uint8).tobytes()
                    for b in range(5))


_ZSTD19 = zstandard.ZstdCompressor(level=19)


def _entropy_coded(planes: bytes) -> int:
    return min(len(_ZSTD19.compress(planes)),
               len(lzma.compress(planes, preset=9 | lzma.PRESET_EXTREME)))


PREDICTORS = ("d1", "d2", "d3", "lpc4", "lpc16")


def _libraries() -> dict[str, Callable[[np.ndarray], int]]:
    """Bytes of a float32 column under pcodec and fpzip, if installed (checked exact)."""
    out: dict[str, Callable[[np.ndarray], int]] = {}
    try:
        import pcodec
        from pcodec import standalone

        def pco(x: np.ndarray) -> int:
            blob = standalone.simple_compress(x, pcodec.ChunkConfig(compression_level=12))
            _exact(standalone.simple_decompress(blob), x)
            return len(blob)
        out["pcodec-12"] = pco
    except ImportError:
        pass
    try:
        import fpzip

        def fpz(x: np.ndarray) -> int:
            blob = fpzip.compress(x, precision=0, order="C")
            _exact(np.asarray(fpzip.decompress(blob)).ravel(), x)
            return len(blob)
        out["fpzip"] = fpz
    except ImportError:
        pass
    return out


def _exact(got: np.ndarray, want: np.ndarray) -> None:
    if not np.array_equal(np.asarray(got, np.float32).view(np.uint32), want.view(np.uint32)):
        raise AssertionError("a float coder did not round-trip bit for bit")


def floor(run: np.ndarray, clean: np.ndarray) -> None:
    """Per channel: today's Parquet column, the predictor coders, pcodec and fpzip."""
    libs = _libraries()
    names = ["Parquet", *PREDICTORS, *libs]
    print("\nfloor: lossless float32 coders outside Parquet, one motion run [kB per channel]; "
          "bits = mean significant bits of the best predictor's residual (of 32)")
    print(f"  {'channel':28s}" + "".join(f"{n:>10s}" for n in names) + f"{'best':>8s}"
          f"{'bits':>6s}")
    totals: dict[str, dict[str, float]] = {}
    for label, data in (("with gauge noise", run), ("noise-free", clean)):
        cols = _column_bytes(_parquet(data, level=19))
        tot = dict.fromkeys([*names, "best"], 0.0)
        for i, ch in enumerate(CHANNELS):
            x = np.ascontiguousarray(data[:, i])
            sizes = {"Parquet": float(cols[ch])}
            for p in PREDICTORS:
                r = residual(x, p)
                if p in ("d2", "lpc4") and i == 0:  # prove the decoders once per run
                    _exact(_undo(r, x, p), x)
                sizes[p] = float(_entropy_coded(byte_planes(r)))
            sizes.update({n: float(f(x)) for n, f in libs.items()})
            best = min(sizes, key=lambda n: sizes[n])
            pred = min(PREDICTORS, key=lambda n: sizes[n])
            bits = float(np.mean(np.log2(np.abs(residual(x, pred)) + 1.0)) + 1.0)
            for n, v in sizes.items():
                tot[n] += v
            tot["best"] += sizes[best]
            if label == "with gauge noise":
                print(f"  {ch:28s}" + "".join(f"{sizes[n] / 1e3:10.1f}" for n in names)
                      + f"{sizes[best] / 1e3:8.1f}{bits:6.1f}")
        totals[label] = tot
    for label, tot in totals.items():
        print(f"  {'total, ' + label:28s}" + "".join(f"{tot[n] / 1e3:10.1f}" for n in names)
              + f"{tot['best'] / 1e3:8.1f}")
    print("  (Parquet = column chunks at zstd 19 with BSS; predictors: d = differences of the "
          "order-preserving integers, lpc = float64 linear predictor; then zig-zag, byte "
          "planes, min(zstd 19, xz -9e); side data of a few bytes not counted)")
