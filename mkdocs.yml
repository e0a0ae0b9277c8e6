# The documentation site: `make docs` builds it (strict) into site/ (not in git).
site_name: sdn-drake
site_description: Switching density networks for Drake
repo_url: https://example.invalid/sdn-drake
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
nav:
  - Home: index.md
  - Tasks:
      - The pendulum (make demo): pendulum.md
      - The PR2-style arm: inspection.md
      - The suitcase: suitcase.md
  - Identify your own controller: identify.md
  - Re-using the modes as options: options.md
  - Using a learned controller: using.md
  - Commands and config files: commands.md
  - Speed: speed.md
  - Beyond one machine (Ray): scale.md
  - How the pendulum identification works: how-it-works.md
  - Layout of the code: layout.md
  - API reference: api.md
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          options:
            show_source: false
            docstring_style: google
            docstring_options:
              warn_missing_types: false   # the signatures carry the types where they help
            show_root_heading: true
            members_order: source
exclude_docs: |
  results/
