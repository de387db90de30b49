"""Semi-public steps of jaxsimp's pipelines: stable enough to build on, but not entry points.

`simplify` is `check_points` → `octree_simplify` or `contract`; `reconstruct_lod` is
`simplify` → `reconstruct` → `one_ring_hierarchy` / `depth_first_hierarchy` → `level_meshes`.
Call these to run one step alone (e.g. the octree at a fixed flatness, without the isolated
point drop and Morton order of `simplify`), or to reuse a kernel (`eigh3_smallest`,
`eigh3_values`, `covariance_eigh`, `cell_variation` (the octree's per-cell PCA),
`plane_quadrics`), or refine an affine + PCA model in world space by least squares
(`refine_pca`, the codec's `refine` option).

Tools build on three more groups, so that they use the library only through public names: the
atomic file writers (`atomic_path`, `atomic_write`, `export_usd_layer`,
`remove_stale_temporaries`), the OBJ parser (`parse_obj`, which the `apca` codec reads its OBJ
frames with) and the command-line core that the `jaxsimp` and `apca` tools share (`cli_main`,
`build_parser`, `add_command`, `check_output`, `HelpFormatter`, `write_report`, `status`,
`steps`).
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach(
    "jaxsimp",  # the steps live in sibling subpackages of this module
    submod_attrs={
        "_anim._metrics": ["ErrorSums"],
        "_anim._refine": ["Refined", "refine_pca"],
        "_anim._synthetic": ["SkinnedCharacter", "skinned_character"],
        "_points._eigh3": ["eigh3_smallest", "eigh3_values"],
        "_points._coplanarity": ["cell_variation"],
        "_points._normals": ["covariance_eigh"],
        "_points._octree": ["OctreeResult", "octree_simplify"],
        "_points._contraction": ["ContractionResult", "contract", "plane_quadrics"],
        "_points._simplify": ["check_points"],
        "_points._neighbours": ["far_points"],
        "_mesh._hierarchy": [
            "depth_first_hierarchy",
            "level_meshes",
            "one_ring_hierarchy",
            "vertex_quadrics",
        ],
        "_mesh._lod": ["level_counts"],
        "_mesh._topology": ["boundary_loops", "fill_small_holes"],
        "_io._meshes": ["MESH_SUFFIXES"],
        "_io._obj": ["ObjMesh", "parse_obj"],
        "_io._files": [
            "atomic_path",
            "atomic_write",
            "export_usd_layer",
            "remove_stale_temporaries",
            "temporary_sibling",
        ],
        "_cli._core": [
            "HelpFormatter",
            "add_command",
            "build_parser",
            "check_output",
            "cli_main",
            "configure_process",
            "console",
            "status",
            "steps",
            "write_report",
        ],
    },
)
