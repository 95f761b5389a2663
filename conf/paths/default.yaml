# Everything the run writes. UVT_CACHE (env) overrides the cache root.
root_dir: ${uvt.cwd:}
output_dir: ${paths.root_dir}/outputs
cache_dir: ${oc.env:UVT_CACHE,${paths.root_dir}/.cache/uvt}
run_dir: ${hydra:runtime.output_dir}
