scene_noise = static_library('scene-noise', 'noise.c', dependencies : m_dep)
executable('gen-scenes', 'gen_scenes.c', dependencies : pbdr_internal_dep, link_with : scene_noise)
