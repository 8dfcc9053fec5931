# The tailwncs documentation: `mkdocs build --strict` (warnings are errors), site in target/site.
#
# Why MkDocs + mkdocstrings rather than Sphinx + autodoc: the project's prose (README.md,
# docs/model.md) is Markdown, which MkDocs renders as it is (Sphinx would need MyST and its own
# dialect); mkdocstrings' Python handler reads the API statically with griffe, from the sources
# and the extension's type stub (`_tailcore.pyi`), so documenting the compiled module needs no
# import of it, where autodoc imports every module (and so gymnasium, the compiled core, ...);
# the docstrings are Markdown-friendly prose with ``code`` spans, not reST field lists, and the
# few reST roles they use are rendered by a small griffe extension (docs/hooks/griffe_docstrings.py).
# The command-line page is generated on every build by a hook (docs/hooks/cli_reference.py).
site_name: tailwncs
site_description: Rust-accelerated communication-and-control co-design for wireless networked control systems
docs_dir: docs
site_dir: target/site # git-ignored with the rest of target/
exclude_docs: |
  hooks/

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
    - toc.follow

nav:
  - Home: index.md
  - The model: model.md
  - Design: design.md
  - Examples: examples.md
  - Your own plant: own_plant.md
  - A design for your fleet: your_fleet.md
  - Command line: cli.md
  - API reference:
      - tailwncs: api/tailwncs.md
      - Errors: api/errors.md
      - Kernels: api/kernels.md
      - Numpy reference: api/reference.md
      - Reinforcement learning: api/rl.md
      - Experiments: api/experiments.md

hooks:
  - docs/hooks/cli_reference.py

validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [examples]
      check_paths: true

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [python]
          options:
            # Static analysis (griffe) of python/tailwncs; the compiled tailwncs._tailcore is read
            # from its stub _tailcore.pyi and is not rendered itself (kernels.py documents it).
            allow_inspection: false
            extensions:
              - docs/hooks/griffe_docstrings.py
            docstring_style: google
            docstring_section_style: list
            filters: ["!^_", "!^model_config$"]
            show_if_no_docstring: true
            line_length: 80
            members_order: source
            heading_level: 2
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            merge_init_into_class: true
            show_labels: false
