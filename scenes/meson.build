executable('gen-scenes', 'gen_scenes.c', dependencies : pbdr_internal_dep)
